"""The zoo: pretrained agents shipped inside the package, each with a model card, so a person can play against
a trained agent, or a researcher pair with one, with nothing trained first.

    from jaxcook import zoo
    zoo.list_agents()                          # ["bc_train/cramped_room", "fcp/cramped_room", ...]
    agent = zoo.load("zoo:fcp/cramped_room")   # .policy, .params (a jaxcook Policy and its params), .card
    agent = zoo.load("fcp/cramped_room", layout="cramped_room")   # refused for a layout it was not trained on

Names are ``KIND/LAYOUT`` (the ``zoo:`` prefix optional; either naming scheme of a layout); the kinds are
:data:`jaxcook.zoo.recipe.KINDS` (``sp``, ``fcp``, ``ppo_bc``, ``bc_train``, ``h_proxy``). Each agent is a
directory ``jaxcook/zoo/agents/KIND/LAYOUT/`` with ``agent.ckpt`` (the checkpoint) and ``card.json`` /
``card.md`` (the command that trained it, the commit, its config, the env spec and its scores: self-play, with
H_proxy, cross-play with the layout's other zoo agents). ``python train/zoo.py`` regenerates all of it.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax

from jaxcook.agents.loading import env_spec, load_policies
from jaxcook.agents.policy import BCPolicy, NetworkPolicy
from jaxcook.env import EnvSpec
from jaxcook.env.layouts import LayoutError, canonical_name
from jaxcook.human.bc import load_bc
from jaxcook.io.checkpoints import read_metadata
from jaxcook.zoo.recipe import KINDS

ZOO_DIR = Path(__file__).resolve().parent / "agents"
PREFIX = "zoo:"


class ZooError(ValueError):
    """An unknown zoo name, or a zoo agent asked for a layout it was not trained on; the message says which
    agents exist."""


@dataclasses.dataclass(frozen=True)
class ZooAgent:
    name: str  # KIND/LAYOUT
    kind: str
    layout: str
    policy: Any  # a jaxcook Policy (NetworkPolicy or BCPolicy): hashable, static
    params: Any = dataclasses.field(compare=False, hash=False, repr=False)
    card: dict = dataclasses.field(compare=False, hash=False, repr=False, default_factory=dict)
    path: Path | None = None
    env: EnvSpec | None = None  # what it was trained in (its checkpoint's env spec)

    @property
    def description(self) -> str:
        return KINDS[self.kind]


def list_agents(root: Path = ZOO_DIR) -> list[str]:
    """Every agent the zoo holds, ``KIND/LAYOUT``, sorted."""
    if not root.is_dir():
        return []
    return sorted(f"{p.parent.parent.name}/{p.parent.name}" for p in root.glob("*/*/agent.ckpt"))


def _parse(name: str) -> tuple[str, str]:
    if not isinstance(name, str) or not name:
        raise ZooError("a zoo name is KIND/LAYOUT, e.g. zoo:fcp/cramped_room")
    bare = name[len(PREFIX):] if name.startswith(PREFIX) else name
    kind, sep, layout = bare.partition("/")
    if not sep or not kind or not layout:
        raise ZooError(f"{name!r}: a zoo name is KIND/LAYOUT, e.g. zoo:fcp/cramped_room; the zoo holds "
                       f"{list_agents() or 'nothing (run python train/zoo.py)'}")
    try:
        layout = canonical_name(layout)
    except LayoutError:
        pass  # reported below, with what exists
    return kind, layout


def card(name: str, root: Path = ZOO_DIR) -> dict:
    """The model card (``card.json``) of a zoo agent."""
    kind, layout = _parse(name)
    return json.loads((_path(name, kind, layout, root).parent / "card.json").read_text())


def _path(name: str, kind: str, layout: str, root: Path) -> Path:
    path = root / kind / layout / "agent.ckpt"
    if not path.is_file():
        have = list_agents(root)
        if kind not in KINDS:
            why = f"no kind {kind!r} (kinds: {', '.join(KINDS)})"
        else:
            why = f"no {kind} agent for layout {layout!r}"
        raise ZooError(f"{name!r}: {why}; the zoo holds {have or 'nothing (run python train/zoo.py)'}")
    return path


def locate(name: str, root: Path = ZOO_DIR) -> Path:
    """The checkpoint of a zoo agent, found without loading it (:class:`ZooError` for a name the zoo lacks)."""
    kind, layout = _parse(name)
    return _path(name, kind, layout, root)


def load(name: str, layout: str | None = None, root: Path = ZOO_DIR) -> ZooAgent:
    """A zoo agent by name (``zoo:KIND/LAYOUT`` or ``KIND/LAYOUT``). ``layout``: the layout it is to play; one it
    was not trained on is refused (a zoo agent plays only its own layout)."""
    kind, lay = _parse(name)
    path = _path(name, kind, lay, root)
    if layout is not None:
        try:
            want = canonical_name(layout)
        except LayoutError:
            want = layout
        if want != lay:
            others = [n for n in list_agents(root) if n.split("/")[1] == want]
            raise ZooError(f"zoo agent {kind}/{lay} was trained on {lay}, not {layout}; it plays only its own layout"
                           f" (for {layout}: {others or 'none in the zoo'})")
    meta = read_metadata(path)
    if meta.get("kind") == "bc":
        network, params, meta = load_bc(path, layout=lay)
        policy = BCPolicy(network, obs=meta["obs"], stuck_time=3)
    else:
        _, stacked, network, meta = load_policies([path])
        params = jax.tree.map(lambda x: x[0], stacked)
        policy = NetworkPolicy(network, meta["obs"])
    card_file = path.parent / "card.json"
    info = json.loads(card_file.read_text()) if card_file.is_file() else {}
    return ZooAgent(f"{kind}/{lay}", kind, lay, policy, params, info, path, env_spec(meta))
