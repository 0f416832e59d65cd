"""AI partners for the play server: any policy of :mod:`jaxcook.agents.policy`, from what training wrote.

:func:`load_partner` takes what an operator types after ``--partner`` (never what a client sends) and returns
a :class:`Partner`: the policy (a static, hashable description), its params, the layout it was trained on and
a one-line description for the page. Accepted:

=====================================  ==================================================================
``random``                             uniformly random actions
``scripted`` / ``scripted:0.05``       the greedy scripted cook (random with probability epsilon, default 0.1)
``runs/selfplay_cramped_room``         a run of ``train/selfplay.py`` / ``train/ppo_bc.py``: the final
                                       checkpoint of its first seed (``population/``)
``runs/fcp_cramped_room``              an FCP run of ``train/fcp.py``: the stage-2 agent
``runs/.../population/seed1_ckpt3.ckpt`` one kept checkpoint (PPO network, or BC model by its metadata)
``runs/bc/cramped_room/train``         a BC model directory of ``train/bc.py`` (``model.ckpt``), played with
                                       the reference's "unstuck" rule
``runs/coop/coop.json`` (or its dir)   the AA agent of ``train/coop.py`` (its carry is kept per game)
``zoo:fcp/cramped_room``               a pretrained agent shipped with jaxcook (:mod:`jaxcook.zoo`)
=====================================  ==================================================================

A spec that cannot be used raises :class:`PartnerError` naming the spec and the problem.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax

from jaxcook.agents.loading import PolicyLoadError, checkpoint_paths, load_policies
from jaxcook.agents.policy import BCPolicy, NetworkPolicy, RandomPolicy, ScriptedPolicy
from jaxcook.archetypes.agent import DEFAULT_RULE, AAAgent
from jaxcook.archetypes.coop import load_aa_agent
from jaxcook.env.layouts import LayoutError, canonical_name
from jaxcook.human.bc import load_bc
from jaxcook.io.checkpoints import CheckpointError, read_metadata
from jaxcook.zoo import PREFIX as ZOO_PREFIX
from jaxcook.zoo import ZooError
from jaxcook.zoo import list_agents as zoo_agents
from jaxcook.zoo import load as load_zoo

#: the seat name of a person (a "partner" that is not a policy)
HUMAN = "human"
#: policies whose ``act`` ignores ``env_params``; any other policy is called once per game (vmapped), so it
#: sees each game's own (padded) layout params
BATCH_PARAMS_FREE = (NetworkPolicy, BCPolicy, RandomPolicy, AAAgent)


class PartnerError(ValueError):
    """A partner spec that cannot be loaded; the message names the spec and the problem."""


@dataclasses.dataclass(frozen=True)
class Partner:
    """A policy that can take a seat: ``policy.act(params, obs, state, seat, carry, key, env_params)``."""

    name: str
    kind: str  # "random", "scripted", "ppo", "bc", "aa"
    policy: Any  # hashable: the compiled tick is shared by every server with the same policies
    params: Any = dataclasses.field(compare=False, hash=False, repr=False)
    layout: str | None = None  # the layout it was trained on (None: it plays any)
    description: str = ""
    source: str = ""  # the operator's spec (shown to the admin, never to players)

    @property
    def obs(self) -> str | None:
        return self.policy.obs

    @property
    def per_game_params(self) -> bool:
        """Whether its ``act`` reads ``env_params`` (the scripted cook): then it is vmapped over games."""
        return not isinstance(self.policy, BATCH_PARAMS_FREE)

    def public(self) -> dict:
        """What the page may know: name, kind, description, layout."""
        return {"name": self.name, "kind": self.kind, "description": self.description, "layout": self.layout}


def _first_final_checkpoint(run_dir: Path) -> Path:
    paths = checkpoint_paths([run_dir], final_only=True)
    return paths[0]  # sorted by (seed, checkpoint): the first seed's final checkpoint


def _from_checkpoint(path: Path, name: str, spec: str) -> Partner:
    meta = read_metadata(path)
    layout = meta.get("layout")
    if meta.get("kind") == "bc":
        network, params, meta = load_bc(path)
        policy = BCPolicy(network, obs=meta["obs"], stuck_time=3)
        desc = f"behaviour-cloned human model ({meta['layout']}, {meta.get('split', '?')} split)"
        return Partner(name, "bc", policy, params, canonical_name(layout), desc, spec)
    _, stacked, network, meta = load_policies([path])
    params = jax.tree.map(lambda x: x[0], stacked)
    kind = meta.get("kind", "selfplay")
    desc = f"PPO agent ({kind}, {meta['layout']}, {meta.get('env_steps', 0):,} env steps)"
    return Partner(name, "ppo", NetworkPolicy(network, meta["obs"]), params, canonical_name(layout), desc, spec)


def _from_coop(path: Path, name: str, spec: str, aa_rule: str) -> Partner:
    d = json.loads(path.read_text())
    if not isinstance(d, dict) or not d.get("models"):
        raise PartnerError(f"--partner {spec}: {path} is not a coop.json of train/coop.py (no 'models')")
    agent, params = load_aa_agent(path, rule=aa_rule)
    layout = read_metadata(Path(d["models"][0]["model"])).get("layout")
    desc = f"archetypal-analysis agent ({agent.num_models} cooperative models, rule {aa_rule!r})"
    return Partner(name, "aa", agent, params, canonical_name(layout), desc, spec)


def _from_zoo(spec: str, name: str | None) -> Partner:
    try:
        agent = load_zoo(spec)
    except ZooError as e:
        raise PartnerError(f"--partner {spec}: {e}") from None
    kind = "bc" if isinstance(agent.policy, BCPolicy) else "ppo"
    score = agent.card.get("scores", {})
    extra = f"; self-play {score['self_play']:.0f}" if score.get("self_play") is not None else ""
    return Partner(name or agent.name.replace("/", "_"), kind, agent.policy, agent.params, agent.layout,
                   f"zoo agent: {agent.description} ({agent.layout}{extra})", spec)


def default_partners() -> list[str]:
    """What the play server offers when no ``--partner`` is given: the zoo's FCP agent of every layout it holds,
    then the scripted cook and random."""
    return [f"{ZOO_PREFIX}{n}" for n in zoo_agents() if n.startswith("fcp/")] + ["scripted", "random"]


def load_partner(spec: str, name: str | None = None, aa_rule: str = DEFAULT_RULE) -> Partner:
    """A :class:`Partner` from an operator's spec (see the module docstring); ``name`` defaults to a short
    name derived from the spec."""
    if not isinstance(spec, str) or not spec:
        raise PartnerError("a partner spec must be a non-empty string")
    if spec.startswith(ZOO_PREFIX):
        return _from_zoo(spec, name)
    head, _, arg = spec.partition(":")
    if head == "random" and not arg:
        return Partner(name or "random", "random", RandomPolicy(), (), None, "uniformly random moves", spec)
    if head == "scripted":
        try:
            eps = float(arg) if arg else 0.1
        except ValueError:
            raise PartnerError(f"--partner {spec}: scripted:EPSILON needs a number, got {arg!r}") from None
        if not 0.0 <= eps <= 1.0:
            raise PartnerError(f"--partner {spec}: epsilon must be in [0, 1], got {eps}")
        return Partner(name or "scripted", "scripted", ScriptedPolicy(epsilon=eps), (), None,
                       f"scripted greedy cook (random {eps:.0%} of the time)", spec)
    path = Path(spec)
    default_name = name or (path.parent.name if path.name in ("coop.json", "model.ckpt") else path.stem or path.name)
    try:
        if path.is_file() and path.suffix == ".json":
            return _from_coop(path, default_name, spec, aa_rule)
        if path.is_file():
            return _from_checkpoint(path, default_name, spec)
        if path.is_dir():
            if (path / "coop.json").is_file():
                return _from_coop(path / "coop.json", name or path.name, spec, aa_rule)
            if (path / "model.ckpt").is_file():
                return _from_checkpoint(path / "model.ckpt", name or path.name, spec)
            if (path / "stage2" / "population").is_dir():
                return _from_checkpoint(_first_final_checkpoint(path / "stage2"), name or path.name, spec)
            if (path / "population").is_dir():
                return _from_checkpoint(_first_final_checkpoint(path), name or path.name, spec)
            raise PartnerError(f"--partner {spec}: a directory, but not a run (population/), an FCP run "
                               "(stage2/), a BC model (model.ckpt) or an AA agent (coop.json)")
    except (CheckpointError, PolicyLoadError, LayoutError, KeyError, ValueError, OSError) as e:
        if isinstance(e, PartnerError):
            raise
        raise PartnerError(f"--partner {spec}: {e}") from None
    raise PartnerError(f"--partner {spec}: no such file or directory, and not 'random', 'scripted[:EPS]' or "
                       f"'{ZOO_PREFIX}KIND/LAYOUT'")
