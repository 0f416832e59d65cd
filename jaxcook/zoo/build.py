"""Building the zoo from its training runs (``train/zoo.py``): each final checkpoint copied into
``jaxcook/zoo/agents/KIND/LAYOUT/agent.ckpt`` and its model card written beside it.

The scores: mean sparse return per 400-step game (sampled actions, the 2019 evaluations' rule) of the agent with
itself, with H_proxy and with each of the layout's other zoo agents, both seatings, in chunks of
:data:`CHUNK` games per seating; chunk ``c`` of a pairing is played with ``fold_in(pair key, c)`` by one compiled
program of fixed size, so the card's per-game returns can be replayed exactly from the checkpoints, a chunk at a
time: :func:`replay_chunk` for one pairing, :func:`replay_pairings` for all of a layout's pairings in one call of
one compiled program (:class:`EitherPolicy`: what the cards are scored with, and what the suite's test replays;
both give the same games).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import shutil
import subprocess
import time
import zlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.play import jit_play_both_seats, play_both_seats
from jaxcook.agents.policy import BCPolicy, NetworkPolicy
from jaxcook.agents.rundir import RunDir
from jaxcook.env import EnvSpec, Overcooked
from jaxcook.env.layouts import layout_spec
from jaxcook.io.checkpoints import read_metadata
from jaxcook.zoo import PREFIX, ZOO_DIR, ZooAgent, ZooError, load
from jaxcook.zoo.recipe import KINDS, RECIPES, bc_command, fcp_command, ppo_bc_command, shell

CHUNK = 8  # games per seating in one compiled call
ROOT = Path(__file__).resolve().parents[2]


def _final(population: Path) -> Path:
    paths = list(RunDir(population.parent).kept(seeds=[0]).values())
    if not paths:
        raise ZooError(f"{population}: no seed0 checkpoints (has the run finished?)")
    return paths[-1]


def sources(runs: Path, layout: str) -> dict[str, tuple[Path, list[str]]]:
    """kind -> (the final checkpoint of its run, the command that trained it), for the runs that exist."""
    r = RECIPES[layout]
    cand = {
        "sp": (runs / layout / "fcp" / "stage1" / "population", fcp_command(r, runs)),
        "fcp": (runs / layout / "fcp" / "stage2" / "population", fcp_command(r, runs)),
        "ppo_bc": (runs / layout / "ppo_bc" / "population", ppo_bc_command(r, runs)),
        "bc_train": (runs / "bc" / layout / "train" / "model.ckpt", bc_command(runs)),
        "h_proxy": (runs / "bc" / layout / "test" / "model.ckpt", bc_command(runs)),
    }
    out = {}
    for kind, (where, cmd) in cand.items():
        if where.suffix == ".ckpt":
            if where.is_file():
                out[kind] = (where, cmd)
        elif where.is_dir() and RunDir(where.parent).kept(seeds=[0]) and _finished(where.parent):
            out[kind] = (_final(where), cmd)
    return out


def _finished(run_dir: Path) -> bool:
    """Whether a run kept all its checkpoints (the last is its final one)."""
    run = RunDir(run_dir)
    meta = run.read_run()
    if meta is None:
        return False
    return len(run.kept(seeds=[0])) >= len(meta["config"]["checkpoint_fractions"])


def pair_key(seed: int, a: str, b: str) -> jax.Array:
    """The key of a pairing: from the seed and both names (stable across runs and machines)."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), zlib.crc32(f"{a}|{b}".encode()) & 0x7FFFFFFF)


def replay_chunk(a: ZooAgent, b: ZooAgent, seed: int, chunk: int) -> np.ndarray:
    """float32 [2, CHUNK]: chunk ``chunk`` of the games of ``a`` with ``b`` (``a`` in seat 0, then seat 1)."""
    params = a.env.params()
    key = jax.random.fold_in(pair_key(seed, a.name, b.name), chunk)
    return np.asarray(jit_play_both_seats(params, a.policy, a.params, b.policy, b.params, key, CHUNK))


@dataclasses.dataclass(frozen=True)
class EitherPolicy:
    """A zoo agent of either kind as one policy, so one compiled game loop plays every pairing of a layout: both
    the network and the BC model act each step, on the same key their own game loop would give them, and the
    game's own kind is kept (params ``(network params, BC params, is_bc)``). Each reads its own observation of
    the state, computed as the game loop computes it; so a game plays exactly as with the agent's own policy."""

    network: NetworkPolicy
    bc: BCPolicy
    obs: None = None

    def init_carry(self, batch: int):
        return self.bc.init_carry(batch)

    def act(self, params, obs, state, seat, carry, key, env_params):
        net_params, bc_params, is_bc = params

        def own(name):
            both = jax.vmap(Overcooked(obs=name).observe, in_axes=(0, None))(state, env_params)
            return jnp.take_along_axis(both, seat.reshape((-1, 1) + (1,) * (both.ndim - 2)), axis=1)[:, 0]

        a_net, _ = self.network.act(net_params, own(self.network.obs), state, seat, (), key, env_params)
        a_bc, carry = self.bc.act(bc_params, own(self.bc.obs), state, seat, carry, key, env_params)
        return jnp.where(is_bc, a_bc, a_net), carry

    def reset(self, carry, done):
        return self.bc.reset(carry, done)


@functools.partial(jax.jit, static_argnames=("policy", "num_games"))
def _play_pairings(env_params, policy: EitherPolicy, params_a, params_b, keys, num_games: int):
    return jax.vmap(lambda pa, pb, k: play_both_seats(env_params, policy, pa, policy, pb, k, num_games))(
        params_a, params_b, keys)


def replay_pairings(agents: dict[str, ZooAgent], pairings: list[tuple[str, str]], seed: int, chunk: int) -> np.ndarray:
    """float32 [len(pairings), 2, CHUNK]: chunk ``chunk`` of each pairing ``(kind a, kind b)`` of one layout's
    ``agents`` (kind -> agent), as :func:`replay_chunk` plays it, but every pairing in one call of one compiled
    program (:class:`EitherPolicy`; one compile per layout shape, where :func:`replay_chunk` compiles one game loop
    per combination of policy kinds). The layout needs a network agent and a BC agent."""
    nets = [a for a in agents.values() if isinstance(a.policy, NetworkPolicy)]
    bcs = [a for a in agents.values() if isinstance(a.policy, BCPolicy)]
    if not nets or not bcs:
        raise ZooError(f"replay_pairings needs a network agent and a BC agent, got {sorted(agents)}")
    policy = EitherPolicy(nets[0].policy, bcs[0].policy)
    for a in nets + bcs:
        if a.policy != (policy.network if a in nets else policy.bc):
            raise ZooError(f"{a.name}: its policy differs from {(nets if a in nets else bcs)[0].name}'s; "
                           "replay it with replay_chunk")

    def params(kind):
        a = agents[kind]
        is_bc = isinstance(a.policy, BCPolicy)
        return (nets[0].params if is_bc else a.params, a.params if is_bc else bcs[0].params, jnp.asarray(is_bc))

    def stack(trees):
        return jax.tree.map(lambda *x: jnp.stack(x), *trees)

    layout = next(iter(agents.values())).layout
    keys = jnp.stack([jax.random.fold_in(pair_key(seed, agents[a].name, agents[b].name), chunk) for a, b in pairings])
    out = _play_pairings(EnvSpec(layout, obs=None).params(), policy, stack([params(a) for a, _ in pairings]),
                         stack([params(b) for _, b in pairings]), keys, CHUNK)
    return np.asarray(out)


def score_pair(a: ZooAgent, b: ZooAgent, seed: int, chunks: int) -> np.ndarray:
    """float32 [chunks, 2, CHUNK]: every game of the pairing."""
    return np.stack([replay_chunk(a, b, seed, c) for c in range(chunks)])


def _commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True)
        # the code that trains and scores, not the zoo's own files (which this build is writing)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "jaxcook", "train", ":!jaxcook/zoo/agents"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return head.stdout.strip() + ("+uncommitted changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"


def env_spec(layout: str) -> dict:
    p = EnvSpec(layout, obs=None).params()
    return {"layout": layout, "grid": list(layout_spec(layout).grid), "rules": "2019", "horizon": int(p.horizon),
            "cook_time": int(p.cook_time), "soup_value": float(p.soup_value),
            "shaped_rewards": {"onion_in_pot": float(p.onion_in_pot_reward),
                               "dish_pickup": float(p.dish_pickup_reward),
                               "soup_pickup": float(p.soup_pickup_reward)}}


def _card_md(c: dict) -> str:
    s = c["scores"]
    lines = [f"# {c['name']}: {c['description']}", "",
             f"Layout **{c['layout']}** (2019 rules, {c['env']['horizon']}-step games). Load it with "
             f"`jaxcook.zoo.load(\"{PREFIX}{c['name']}\")` or `--partner {PREFIX}{c['name']}`.", "",
             "## Scores", "",
             f"Mean sparse return per game ({s['games_per_seating']} games in each seat, sampled actions, seed "
             f"{s['seed']}):", "",
             f"- self-play (with itself): **{s['self_play']:.1f}**"]
    if s.get("with_h_proxy") is not None:
        lines.append(f"- with H_proxy (the human proxy): **{s['with_h_proxy']:.1f}**")
    lines += ["", "| partner | mean return | seat 0 | seat 1 |", "|---|---|---|---|"]
    for other, v in s["pairs"].items():
        lines.append(f"| {other} | {v['mean']:.1f} | {v['seat0']:.1f} | {v['seat1']:.1f} |")
    t = c["training"]
    lines += ["", "## Training", "", f"    {c['command']}", "",
              f"Commit {c['commit']}; {t.get('env_steps', 'n/a')} env steps; source checkpoint "
              f"`{c['source']}` (sha256 {c['sha256'][:16]}...). Config: `card.json` (`config`)."]
    return "\n".join(lines) + "\n"


def build_zoo(runs: str | Path, layouts=None, eval_games: int = 32, seed: int = 0, root: Path = ZOO_DIR,
              log=print) -> list[str]:
    """Copy the finished runs' agents of ``layouts`` into the zoo and write their cards; returns their names.
    Layouts whose runs are missing keep whatever the zoo has for them (nothing is deleted)."""
    runs = Path(runs)
    chunks = max(1, -(-eval_games // CHUNK))
    built = []
    for layout in layouts or RECIPES:
        src = sources(runs, layout)
        if not src:
            log(f"[zoo] {layout}: no finished runs under {runs}; skipped")
            continue
        for kind, (ckpt, _) in src.items():
            dest = root / kind / layout
            dest.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(ckpt, dest / "agent.ckpt")
        agents = {kind: load(f"{kind}/{layout}", root=root) for kind in src}
        t0 = time.time()
        pairings = [(a, b) for a in agents for b in agents]
        if any(isinstance(a.policy, BCPolicy) for a in agents.values()) and \
                any(isinstance(a.policy, NetworkPolicy) for a in agents.values()):
            per_chunk = [replay_pairings(agents, pairings, seed, c) for c in range(chunks)]  # one compiled program
            games = {pair: np.stack([g[i] for g in per_chunk]) for i, pair in enumerate(pairings)}
        else:
            games = {(a, b): score_pair(agents[a], agents[b], seed, chunks) for a, b in pairings}
        log(f"[zoo] {layout}: {len(agents)} agents, {len(games)} pairings x {chunks * CHUNK} games per seat in "
            f"{time.time() - t0:.0f} s")
        for kind, agent in agents.items():
            ckpt, cmd = src[kind]
            meta = read_metadata(ckpt)
            pairs = {}
            for other in agents:
                g = games[(kind, other)]
                pairs[f"{other}/{layout}"] = {"mean": float(g.mean()), "seat0": float(g[:, 0].mean()),
                                              "seat1": float(g[:, 1].mean()), "games": g.tolist()}
            c = {"name": agent.name, "kind": kind, "description": KINDS[kind], "layout": layout,
                 "command": shell(cmd), "commit": _commit(), "source": str(ckpt),
                 "sha256": hashlib.sha256((root / kind / layout / "agent.ckpt").read_bytes()).hexdigest(),
                 "policy": {"class": type(agent.policy).__name__, "obs": agent.policy.obs,
                            "network": meta.get("network"), "hidden": meta.get("hidden")},
                 "config": meta.get("config", {}), "env": env_spec(layout),
                 "training": {k: meta[k] for k in ("env_steps", "update", "seed", "epoch", "val_acc", "split")
                              if k in meta},
                 "scores": {"self_play": pairs[f"{kind}/{layout}"]["mean"],
                            "with_h_proxy": pairs[f"h_proxy/{layout}"]["mean"] if "h_proxy" in agents else None,
                            "seed": seed, "games_per_seating": chunks * CHUNK, "chunk": CHUNK,
                            "rule": "mean sparse return per 400-step game, sampled actions, both seatings",
                            "pairs": pairs}}
            (root / kind / layout / "card.json").write_text(json.dumps(c, indent=1) + "\n")
            (root / kind / layout / "card.md").write_text(_card_md(c))
            built.append(agent.name)
    _write_index(root)
    return built


def _write_index(root: Path) -> None:
    """``agents/README.md``: one table of every agent and its headline scores."""
    rows = ["# The jaxcook zoo", "", "Regenerate: `python train/zoo.py`. One directory per agent (`agent.ckpt`, "
            "`card.json`, `card.md`). Mean sparse return per 400-step game, both seatings.", "",
            "| agent | self-play | with H_proxy | env steps / epochs |", "|---|---|---|---|"]
    for p in sorted(root.glob("*/*/card.json")):
        c = json.loads(p.read_text())
        s, t = c["scores"], c["training"]
        hp = "n/a" if s.get("with_h_proxy") is None else f"{s['with_h_proxy']:.1f}"
        rows.append(f"| [{c['name']}]({c['kind']}/{c['layout']}/card.md) | {s['self_play']:.1f} | {hp} | "
                    f"{t.get('env_steps', t.get('epoch', 'n/a'))} |")
    (root / "README.md").write_text("\n".join(rows) + "\n")
