"""The AA study's evaluation: agents paired with partners they never trained with, both seatings.

An *agent* or *partner* entry is ``(policy, params)`` where ``params`` is stacked on a leading axis (a group
of models of one policy: e.g. 3 PPO_SP seeds, or 12 held-out checkpoints); every member of an agent entry
plays every member of a partner group, in both seats, ``games`` games each. Entries of one policy and network
are played together in one compiled, vmapped program (:func:`run_study`), each member pair with the key it
would have alone. Reported per agent and partner group: the score's mean, SD, SE and coefficient of variation
(the study's Table III), cooperation measures (collisions, the agent's idle steps and blocked moves per game;
for the AA agent its model switches per game and the step after which its leading archetype stopped
changing), and paired Wilcoxon signed-rank tests between agents over the (partner, seat) cells.
"""

from __future__ import annotations

import functools
import itertools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.play import over_pairs, play_with_stats
from jaxcook.archetypes.agent import AAAgent
from jaxcook.archetypes.playdata import study_features
from jaxcook.env.types import Action
from jaxcook.solvers.simplex import simplex_lstsq


def _size(params) -> int:
    leaves = jax.tree.leaves(params)
    return leaves[0].shape[0] if leaves else 1


@functools.partial(jax.jit, static_argnames=("agent", "partner", "games", "horizon"))
def _pair_games(env_params, agent, agent_params, partner, partner_params, keys, games: int, horizon: int):
    """One compiled program per (agent policy, partner policy, games, horizon) and parameter shapes: agents that
    share a network (PPO_SP, PPO_BC, FCP) with groups of one size reuse it."""

    def one(pa, pb, seat, k):
        state, stats, carry = play_with_stats(env_params, agent, pa, partner, pb, k, games, seat, horizon)
        out = {"score": state.sparse_return, **stats}
        if isinstance(agent, AAAgent):
            out["switches"] = carry.switches
            out["settled_at"] = carry.settled_at
            out["usage"] = carry.usage  # [games, K] steps each model acted
        return out

    return over_pairs(one, agent_params, partner_params, keys)


def _pair_keys(key, a: int, p: int) -> jax.Array:
    return jax.random.split(key, a * p).reshape(a, p, -1)


def pair_games(env_params, agent, agent_params, partner, partner_params, key, games: int, horizon: int = 400):
    """Scores and measures of every agent member x partner member x seat: arrays [A, P, 2, games]."""
    keys = _pair_keys(key, _size(agent_params), _size(partner_params))
    return _play_block(env_params, agent, agent_params, partner, partner_params, keys, games, horizon)


def _play_block(env_params, agent, agent_params, partner, partner_params, keys, games: int, horizon: int):
    ap = agent_params if jax.tree.leaves(agent_params) else None
    pp = partner_params if jax.tree.leaves(partner_params) else None
    out = _pair_games(env_params, agent, ap, partner, pp, keys, games=games, horizon=horizon)
    return {k: np.asarray(v) for k, v in out.items()}


def _blocks(entries: dict) -> list[tuple]:
    """Entries that one compiled program can play together: the same policy (static) and parameters of the
    same structure and shapes (bar the leading member axis), concatenated on that axis. ``[(policy, params,
    [(name, start, stop), ...]), ...]`` in the entries' order."""
    out: dict = {}
    for name, (policy, params) in entries.items():
        leaves, treedef = jax.tree.flatten(params)
        sig = (policy, treedef, tuple((np.shape(x)[1:], np.asarray(x).dtype.str) for x in leaves))
        out.setdefault(sig, (policy, []))[1].append((name, params))
    blocks = []
    for policy, members in out.values():
        spans, start = [], 0
        for name, params in members:
            spans.append((name, start, start + _size(params)))
            start += _size(params)
        params = (jax.tree.map(lambda *x: np.concatenate([np.asarray(v) for v in x]), *[m[1] for m in members])
                  if len(members) > 1 else members[0][1])
        blocks.append((policy, params, spans))
    return blocks


def summarise(scores: np.ndarray) -> dict:
    s = np.asarray(scores, np.float64).ravel()
    mean, sd = float(s.mean()), float(s.std(ddof=1)) if s.size > 1 else 0.0
    return {"mean": mean, "sd": sd, "se": sd / np.sqrt(s.size), "cov": sd / mean if mean > 0 else float("nan"),
            "games": int(s.size)}


def run_study(env_params, agents: dict, partner_groups: dict, key, games: int = 20, horizon: int = 400,
              log=print) -> dict:
    """``agents``/``partner_groups``: {name: (policy, stacked params)}. Returns the nested results dict."""
    keys = {}
    for an, gn in itertools.product(agents, partner_groups):  # one key per (agent, group), as pair_games splits it
        key, k = jax.random.split(key)
        keys[(an, gn)] = _pair_keys(k, _size(agents[an][1]), _size(partner_groups[gn][1]))
    raw = {}
    # agents of one network (PPO_SP, PPO_BC, FCP) and groups of one policy play in one compiled program: every
    # member pair with the key it would have alone, then split back (one compile per block pair, not per pair)
    for (ap, apar, aspans), (gp, gpar, gspans) in itertools.product(_blocks(agents), _blocks(partner_groups)):
        block_keys = jnp.concatenate([jnp.concatenate([keys[(an, gn)] for gn, _, _ in gspans], axis=1)
                                      for an, _, _ in aspans])
        log(f"[aa study] {', '.join(n for n, _, _ in aspans)} with {', '.join(n for n, _, _ in gspans)} "
            f"({block_keys.shape[0]} x {block_keys.shape[1]} x 2 seats x {games} games)")
        out = _play_block(env_params, ap, apar, gp, gpar, block_keys, games, horizon)
        for (an, a0, a1), (gn, g0, g1) in itertools.product(aspans, gspans):
            raw[(an, gn)] = {k: v[a0:a1, g0:g1] for k, v in out.items()}
    table = {}
    for an in agents:
        row = {}
        for gn in partner_groups:
            r = raw[(an, gn)]
            cell = summarise(r["score"])
            for m in ("collisions", "idle_a", "blocked_a"):
                cell[m] = float(r[m].mean())
            if "switches" in r:
                cell["switches"] = float(r["switches"].mean())
                cell["settled_at"] = float(r["settled_at"].mean())
                u = r["usage"].astype(np.float64)  # [A, P, 2, games, K]
                cell["usage"] = (u.sum(axis=(0, 2, 3)) / u.sum(axis=(0, 2, 3, 4))[:, None]).tolist()  # [P, K]
            row[gn] = cell
        row["all"] = summarise(np.concatenate([raw[(an, gn)]["score"].ravel() for gn in partner_groups]))
        table[an] = row
    # per (partner, seat) cell: the mean over the agent's members and the games (what the tests pair)
    cells = {an: {gn: raw[(an, gn)]["score"].mean(axis=(0, 3)).ravel().tolist() for gn in partner_groups}
             for an in agents}
    tests = paired_tests({an: np.concatenate([cells[an][gn] for gn in partner_groups]) for an in agents})
    return {"table": table, "tests": tests, "groups": list(partner_groups), "agents": list(agents),
            "games": games, "cells": cells}


def _stays(state, joint, info, params):
    return (joint == Action.STAY).astype(jnp.int32)  # [2]: each player's STAY this step


@functools.partial(jax.jit, static_argnames=("agent", "partner", "games", "horizon"))
def _partner_counts(env_params, agent, agent_params, partner, partner_params, keys, games: int, horizon: int):
    def one(pa, pb, seat, k):
        state, stats, _ = play_with_stats(env_params, agent, pa, partner, pb, k, games, seat, horizon, record=_stays)
        other = lambda x: jnp.where(seat == 0, x[:, 1], x[:, 0])
        return other(state.event_counts), other(stats["record"])  # the partner's [games, E], [games]

    return over_pairs(one, agent_params, partner_params, keys)


def partner_weights(env_params, generalist, generalist_params, partner_groups: dict, archetypes, key,
                    games: int = 16, horizon: int = 400, stays=None) -> dict:
    """{group: float64 [P, K]}: each partner's archetype weights as an agent that plays well sees them: the partner's
    study features in ``games`` full games (each seat) with the ``generalist`` (one member, params unstacked),
    aligned exactly against ``archetypes`` [K, 4] per game (with ``stays`` [K], the archetypes' STAY counts, and
    the partner's, as the AA agent's fifth feature), averaged. What the oracle of :func:`diagnose` knows."""
    gp = jax.tree.map(lambda x: jnp.asarray(x)[None], generalist_params)
    points = np.asarray(archetypes, np.float32)
    if stays is not None:
        points = np.concatenate([points, np.asarray(stays, np.float32)[:, None]], axis=1)
    keys = {}
    for name, (_, params) in partner_groups.items():  # one key per group, as a call per group would split it
        key, k = jax.random.split(key)
        keys[name] = _pair_keys(k, 1, _size(params))
    out = {}
    # groups of one policy play in one compiled program (each member with the key it would have alone)
    for policy, params, spans in _blocks(partner_groups):
        pp = params if jax.tree.leaves(params) else None
        block_keys = jnp.concatenate([keys[name] for name, _, _ in spans], axis=1)
        counts, stay = _partner_counts(env_params, generalist, gp, policy, pp, block_keys, games=games,
                                       horizon=horizon)
        counts, stay = np.asarray(counts)[0], np.asarray(stay)[0]  # [P, 2, games, E], [P, 2, games]
        for name, p0, p1 in spans:
            feats = study_features(counts[p0:p1].astype(np.float32))  # [P, 2, games, 4]
            if stays is not None:
                feats = np.concatenate([feats, stay[p0:p1, ..., None].astype(np.float32)], axis=-1)
            w = np.asarray(simplex_lstsq(feats, points), np.float64)  # [P, 2, games, K]
            out[name] = w.mean(axis=(1, 2))
    return {name: out[name] for name in partner_groups}


def diagnose(res: dict, weights: dict, models: list[str], aa_agents: list[str]) -> dict:
    """Where the AA agent's points go, per partner group: each cooperative model alone (``models``: agent names
    in archetype order), the best of them, the *oracle* (each partner met by the model its known archetype
    weights point to, ``weights`` from :func:`partner_weights`), and each AA agent with the share of steps it
    acted with the oracle's model. Means over the group's (partner, seat) cells."""
    out = {}
    for g, w in weights.items():
        if g not in res["groups"]:
            continue
        cells = {a: np.asarray(res["cells"][a][g], np.float64).reshape(-1, 2) for a in [*models, *aa_agents]}
        pick = np.argmax(w, axis=1)  # [P]
        alone = {m: float(cells[m].mean()) for m in models}
        oracle = np.stack([cells[models[k]][p] for p, k in enumerate(pick)])
        row = {"alone": alone, "best_alone": max(alone, key=alone.get), "oracle": float(oracle.mean()),
               "oracle_models": np.bincount(pick, minlength=len(models)).tolist(), "aa": {}}
        for a in aa_agents:
            usage = np.asarray(res["table"][a][g]["usage"])  # [P, K]
            row["aa"][a] = {"score": float(cells[a].mean()), "with_oracle_model": float(usage[np.arange(len(pick)),
                                                                                            pick].mean()),
                            "usage": usage.mean(0).tolist()}
        out[g] = row
    return out


def format_diagnosis(diag: dict, models: list[str]) -> str:
    short = [m.split(": ", 1)[-1] for m in models]
    lines = ["| partners | " + " | ".join(f"{m} alone" for m in short) + " | oracle (models chosen) | " +
             "AA rules: score (steps with the oracle's model) |", "|---|" + "---|" * (len(models) + 2)]
    for g, row in diag.items():
        alone = " | ".join(f"**{row['alone'][m]:.1f}**" if m == row["best_alone"] else f"{row['alone'][m]:.1f}"
                           for m in models)
        aa = "; ".join(f"{a.replace('AA ', '')} {v['score']:.1f} ({v['with_oracle_model']:.0%})"
                       for a, v in row["aa"].items())
        lines.append(f"| {g} | {alone} | {row['oracle']:.1f} ({', '.join(map(str, row['oracle_models']))}) | {aa} |")
    return "\n".join(lines)


def mean_ci(x, level: float = 0.95) -> dict:
    """Mean and its two-sided t confidence interval over independent values ``x``."""
    from scipy.stats import t as student_t

    x = np.asarray(x, np.float64).ravel()
    m = float(x.mean())
    if x.size < 2:
        return {"mean": m, "lo": float("nan"), "hi": float("nan"), "n": int(x.size)}
    h = float(student_t.ppf(0.5 + level / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    return {"mean": m, "lo": m - h, "hi": m + h, "n": int(x.size)}


def compare_sets(results: dict[str, dict], groups: tuple[str, ...] = ("held-out seeds", "near archetypes"),
                 baseline: str = "PPO_SP", level: float = 0.95) -> dict:
    """The study over disjoint held-out sets: per set and pooled, each agent's mean with partners of
    ``groups`` (the groups drawn from the held-out set; H_proxy is the same partner in every set) with a t
    interval over (partner, seat) cells, and each agent's paired difference to ``baseline`` with its interval
    and Wilcoxon p. ``results``: {set name: run_study's result (with "cells")}."""
    from scipy.stats import wilcoxon

    names = list(results)
    agents = [a for a in results[names[0]]["agents"] if all(a in r["agents"] for r in results.values())]
    for n, r in results.items():
        if "cells" not in r:
            raise ValueError(f"{n}: no per-cell scores (re-run eval/aa_study.py with this jaxcook)")
        missing = [g for g in groups if g not in r["groups"]]
        if missing:
            raise ValueError(f"{n}: no partner group(s) {missing}")

    def cells(r, a):
        return np.concatenate([np.asarray(r["cells"][a][g], np.float64) for g in groups])

    out = {"sets": names, "groups": list(groups), "baseline": baseline, "level": level, "agents": agents,
           "per_set": {}, "pooled": {}}
    pooled = {a: np.concatenate([cells(results[n], a) for n in names]) for a in agents}
    for key, data in [*((n, {a: cells(results[n], a) for a in agents}) for n in names), ("pooled", pooled)]:
        block = {}
        for a in agents:
            block[a] = {"score": mean_ci(data[a], level)}
            if baseline in data and a != baseline:
                d = data[a] - data[baseline]
                p = 1.0 if np.allclose(d, 0) else float(wilcoxon(d, zero_method="zsplit").pvalue)
                block[a]["vs_baseline"] = mean_ci(d, level) | {"p": p}
        if key == "pooled":
            out["pooled"] = block
        else:
            out["per_set"][key] = block
    return out


def format_sets(cmp: dict) -> str:
    pct = f"{cmp['level']:.0%}"
    lines = [f"partners: {', '.join(cmp['groups'])}; mean over (partner, seat) cells with {pct} t interval; "
             f"difference to {cmp['baseline']} paired by cell (Wilcoxon p)"]
    for key in [*cmp["sets"], "pooled"]:
        block = cmp["pooled"] if key == "pooled" else cmp["per_set"][key]
        lines.append(f"\n{key}:")
        for a in cmp["agents"]:
            s = block[a]["score"]
            line = f"  {a:18s} {s['mean']:6.1f} [{s['lo']:6.1f}, {s['hi']:6.1f}]  ({s['n']} cells)"
            if "vs_baseline" in block[a]:
                d = block[a]["vs_baseline"]
                line += (f"   vs {cmp['baseline']}: {d['mean']:+6.1f} [{d['lo']:+6.1f}, {d['hi']:+6.1f}] "
                         f"p = {d['p']:.3g}")
            lines.append(line)
    return "\n".join(lines)


def paired_tests(cells: dict[str, np.ndarray]) -> dict:
    """Wilcoxon signed-rank test for every pair of agents over matched (partner, seat) cell means."""
    from scipy.stats import wilcoxon

    out = {}
    for a, b in itertools.combinations(cells, 2):
        x, y = cells[a], cells[b]
        diff = x - y
        if np.allclose(diff, 0):
            p = 1.0
        else:
            p = float(wilcoxon(x, y, zero_method="zsplit").pvalue)
        out[f"{a} vs {b}"] = {"mean_diff": float(diff.mean()), "p": p, "cells": len(x)}
    return out


def format_table(res: dict) -> str:
    groups = res["groups"] + ["all"]
    lines = [f"{'agent':18s}" + "".join(f" | {g[:26]:^26s}" for g in groups),
             f"{'':18s}" + "".join(f" | {'mean':>6s} {'SD':>5s} {'SE':>5s} {'CoV':>5s}" for _ in groups)]
    lines.append("-" * len(lines[0]))
    for an, row in res["table"].items():
        lines.append(f"{an:18s}" + "".join(
            f" | {row[g]['mean']:6.1f} {row[g]['sd']:5.1f} {row[g]['se']:5.1f} {row[g]['cov']:5.2f}" for g in groups))
    lines += ["", "cooperation measures per game (all partner groups): collisions, agent idle steps, agent blocked "
              "moves; AA: model switches, step the leading archetype settled"]
    for an, row in res["table"].items():
        cells = [row[g] for g in res["groups"]]
        line = (f"{an:18s} collisions {np.mean([c['collisions'] for c in cells]):6.1f}  idle "
                f"{np.mean([c['idle_a'] for c in cells]):6.1f}  "
                f"blocked {np.mean([c['blocked_a'] for c in cells]):6.1f}")
        if "switches" in cells[0]:
            line += (f"  switches {np.mean([c['switches'] for c in cells]):6.1f}  settled at step "
                     f"{np.mean([c['settled_at'] for c in cells]):6.1f}")
        lines.append(line)
    lines += ["", "paired Wilcoxon signed-rank tests over (partner, seat) cells:"]
    for name, t in res["tests"].items():
        lines.append(f"  {name:40s} mean diff {t['mean_diff']:7.1f}  p = {t['p']:.3g}  ({t['cells']} cells)")
    return "\n".join(lines)


def plot_study(res: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents, groups = res["agents"], res["groups"]
    fig, ax = plt.subplots(figsize=(max(7, 1.4 * len(agents) * len(groups) / 2), 4.5))
    width = 0.8 / len(groups)
    for gi, g in enumerate(groups):
        xs = np.arange(len(agents)) + (gi - (len(groups) - 1) / 2) * width
        ax.bar(xs, [res["table"][a][g]["mean"] for a in agents], width, yerr=[res["table"][a][g]["se"] for a in agents],
               capsize=2, label=g)
    ax.set_xticks(range(len(agents)))
    ax.set_xticklabels(agents, rotation=20, ha="right")
    ax.set_ylabel("mean sparse return per game")
    ax.set_title("Agents with partners they never trained with")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def save_study(res: dict, out_dir) -> dict:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "aa_study.txt").write_text(format_table(res) + "\n")
    (out / "aa_study.json").write_text(json.dumps(res, indent=1))
    files = {"table": out / "aa_study.txt", "json": out / "aa_study.json"}
    try:
        plot_study(res, out / "aa_study.png")
        files["png"] = out / "aa_study.png"
    except ImportError:
        pass
    return files
