"""The player-style study's comparison (its figs. 5.7 / 5.8), re-measured: PPO_SP, PPO with one BC partner and
PPO against the style pool under each schedule, as mean training episode reward (learning curves) and as
score with the human proxy H_proxy (a BC model of the *test* split's people, never a training partner).

Every run is a directory written by :func:`jaxcook.rl.runs.train_population` (``metrics.ckpt`` and the final
checkpoint of each seed in ``population/``). Scores are per seed (mean of both seatings, ``games`` games
each), then mean ± standard error across seeds.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import jax
import numpy as np

from jaxcook.agents.loading import checkpoint_paths, env_spec, load_policies
from jaxcook.agents.play import over_pairs, play
from jaxcook.agents.policy import BCPolicy, NetworkPolicy
from jaxcook.evaluation.crossplay import EvalError
from jaxcook.human.bc import load_bc
from jaxcook.io.checkpoints import load_checkpoint
from jaxcook.io.provenance import provenance, run_records


def training_curve(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(env_steps [U], episode_return [S, U])`` of a run (the training partner's games)."""
    f = Path(run_dir) / "metrics.ckpt"
    if not f.exists():
        raise EvalError(f"{run_dir}: no metrics.ckpt (not a training run?)")
    m = load_checkpoint(f)[0]
    return np.asarray(m["env_steps"])[0], np.asarray(m["episode_return"])


def partner_scores(run_dir: str | Path, partner_ckpt: str | Path, layout: str, games: int = 100, seed: int = 0,
                   stuck_time: int = 3) -> np.ndarray:
    """float [S]: each seed's final agent with a BC partner, mean over both seatings."""
    _, stacked, net, meta = load_policies(checkpoint_paths([run_dir], final_only=True))
    if meta["layout"] != layout:
        raise EvalError(f"{run_dir}: trained on {meta['layout']}, not {layout}")
    net_p, params_p, meta_p = load_bc(partner_ckpt, layout=layout)
    partner = BCPolicy(net_p, obs=meta_p["obs"], stuck_time=stuck_time)
    agent = NetworkPolicy(net, meta["obs"])
    env_params = env_spec(meta).params()
    s = jax.tree.leaves(stacked)[0].shape[0]
    keys = jax.random.split(jax.random.PRNGKey(seed), s)
    ret = np.asarray(_seed_scores(env_params, agent, stacked, partner, params_p, keys, games=games))
    return ret.mean(axis=(1, 2))


@functools.partial(jax.jit, static_argnames=("agent", "partner", "games"))
def _seed_scores(env_params, agent, stacked, partner, partner_params, keys, games: int):
    """[S, 2, games]: each seed's agent with the partner, both seatings; one program per (policies, shapes), so
    every run of a study (they share a network) with every partner model of one shape reuses it."""
    def one(pa, pb, seat, k):
        return play(env_params, agent, pa, partner, pb, k, games, seat).sparse_return

    return over_pairs(one, stacked, jax.tree.map(lambda x: x[None], partner_params), keys[:, None])[:, 0]


def _stat(x) -> tuple[float, float]:
    x = np.asarray(x, np.float64).ravel()
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0


def compare_runs(runs: dict[str, str | Path], partners: dict[str, str | Path], layout: str, games: int = 100,
                 seed: int = 0, tail: float = 0.1, log=print) -> dict:
    """``{run: {"train_return": (mean, se), partner: (mean, se), "per_seed": {...}}}``: the mean training
    episode reward over the last ``tail`` of updates, and the score with each evaluation partner."""
    out = {}
    for name, d in runs.items():
        steps, ret = training_curve(d)
        k = max(1, int(round(tail * ret.shape[1])))
        row = {"train_return": _stat(ret[:, -k:].mean(1)), "env_steps": int(steps[-1]), "seeds": int(ret.shape[0]),
               "per_seed": {"train_return": ret[:, -k:].mean(1).tolist()}}
        for pname, ckpt in partners.items():
            sc = partner_scores(d, ckpt, layout, games, seed)
            row[pname] = _stat(sc)
            row["per_seed"][pname] = sc.tolist()
        log(f"[styles study] {name}: " + " | ".join(f"{k} {v[0]:.1f} ± {v[1]:.1f}" for k, v in row.items()
                                                      if isinstance(v, tuple)))
        out[name] = row
    return out


def format_table(results: dict, partners) -> str:
    cols = ["train_return", *partners]
    head = f"{'agent':28s}" + "".join(f" | {c:>18s}" for c in cols)
    lines = [head, "-" * len(head)]
    for name, row in results.items():
        lines.append(f"{name:28s}" + "".join(f" | {row[c][0]:9.1f} ± {row[c][1]:5.1f}" for c in cols))
    return "\n".join(lines)


def plot_curves(runs: dict[str, str | Path], path: str | Path, title: str) -> None:
    """Mean training episode reward by env step (shaded: min-max over seeds), one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.6))
    for name, d in runs.items():
        steps, ret = training_curve(d)
        (line,) = ax.plot(steps, ret.mean(0), label=f"{name} ({ret.shape[0]} seeds)", lw=1.3)
        ax.fill_between(steps, ret.min(0), ret.max(0), color=line.get_color(), alpha=0.15, lw=0)
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean episode reward with the training partner(s)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_scores(results: dict, partner: str, path: str | Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(names) + 2), 4.2))
    x = np.arange(len(names))
    for key, off, color, label in (("train_return", -0.2, "#8da0cb", "with training partner(s)"),
                                   (partner, 0.2, "#fc8d62", f"with {partner}")):
        m = [results[n][key][0] for n in names]
        se = [results[n][key][1] for n in names]
        ax.bar(x + off, m, 0.4, yerr=se, capsize=3, color=color, edgecolor="k", lw=0.5, label=label)
        for n_i, n in enumerate(names):
            ax.scatter(np.full(len(results[n]["per_seed"][key]), x[n_i] + off), results[n]["per_seed"][key],
                       s=8, color="k", zorder=3)
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("mean sparse return per 400-step game")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def save_report(results: dict, partners, runs: dict, out_dir: str | Path, layout: str) -> dict[str, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table = format_table(results, partners)
    (out_dir / "styles_study.txt").write_text(table + "\n")
    named = {k: str(v) for k, v in partners.items()} if isinstance(partners, dict) else list(partners)
    prov = provenance(runs=run_records(runs), partners=named)
    (out_dir / "styles_study.json").write_text(json.dumps({"layout": layout,
                                                          "runs": {k: str(v) for k, v in runs.items()},
                                                          "results": results, "provenance": prov}, indent=1))
    files = {"table": out_dir / "styles_study.txt", "json": out_dir / "styles_study.json"}
    try:
        plot_curves(runs, out_dir / "learning_curves.png",
                    f"PPO on {layout}: training reward with the training partner(s)")
        first = next(iter(partners))
        plot_scores(results, first, out_dir / "scores.png", f"{layout}: training reward and score with {first}")
        files |= {"curves": out_dir / "learning_curves.png", "scores": out_dir / "scores.png"}
    except ImportError:  # plots are optional
        pass
    return files
