"""Cross-play: mean sparse return (and SE) of every agent with every partner, both seatings.

Agents and partners are kept checkpoints of runs (``population/*.ckpt``); all must share one network,
observation and layout (checked from their metadata). Results come back as arrays and are written as a text
table, JSON and a heatmap PNG.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from jaxcook.agents.loading import env_spec, load_policies
from jaxcook.agents.play import cross_play


class EvalError(ValueError):
    """Agents, partners or runs that cannot be compared as asked."""


def crossplay_table(agent_paths, partner_paths, games: int = 20, seed: int = 0):
    """Returns dict(agents, partners, mean [A, P], se [A, P], by_seat [A, P, 2]) over both seatings."""
    a_names, agents, net, meta = load_policies(agent_paths)
    p_names, partners, _, pmeta = load_policies(partner_paths)
    if (pmeta["network"], pmeta["obs"], pmeta["layout"]) != (meta["network"], meta["obs"], meta["layout"]):
        raise EvalError("agents and partners must share network, observation and layout")
    spec = env_spec(meta)
    diff = spec.differences(env_spec(pmeta))
    if diff:
        raise EvalError(f"agents and partners were trained in other envs ({'; '.join(diff)})")
    env, params = spec.env(), spec.params()
    fn = jax.jit(lambda a, p, k: cross_play(env, params, net, a, p, k, games, spec.horizon))
    returns = np.asarray(fn(agents, partners, jax.random.PRNGKey(seed)))  # [A, P, 2, G]
    flat = returns.reshape(returns.shape[0], returns.shape[1], -1)
    return {"agents": a_names, "partners": p_names, "layout": meta["layout"], "env": spec.to_dict(),
            "games_per_seat": games,
            "mean": flat.mean(-1), "se": flat.std(-1, ddof=1) / np.sqrt(flat.shape[-1]),
            "by_seat": returns.mean(-1)}


def format_table(res, max_cols: int = 40) -> str:
    """The mean ± SE table as text: one row per agent, one column per partner (headed by the partner's checkpoint
    name, whole: columns are as wide as the longest name)."""
    names = [n.split("/")[-1] for n in res["partners"][:max_cols]]
    w = max([12, *(len(n) for n in names)])
    lines = ["agent \\ partner".ljust(30) + " ".join(n.rjust(w) for n in names) + "mean".rjust(8)]
    for i, a in enumerate(res["agents"]):
        row = " ".join(f"{res['mean'][i, j]:6.1f}±{res['se'][i, j]:4.1f}".rjust(w) for j in range(len(names)))
        lines.append(a[-30:].ljust(30) + row + f"  {res['mean'][i].mean():6.1f}")
    return "\n".join(lines)


def save_results(res, out_dir: str | Path, title: str = "cross-play") -> dict[str, Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "crossplay.json", "table": out / "crossplay.txt", "png": out / "crossplay.png"}
    paths["json"].write_text(json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in res.items()},
                                        indent=1))
    paths["table"].write_text(format_table(res) + "\n")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        paths.pop("png")
        return paths
    a, p = len(res["agents"]), len(res["partners"])
    fig, ax = plt.subplots(figsize=(max(6, 0.45 * p + 3), max(4, 0.35 * a + 2)))
    im = ax.imshow(res["mean"], cmap="viridis", aspect="auto")
    ax.set_xticks(range(p), [n.split("/")[-1] for n in res["partners"]], rotation=90, fontsize=7)
    ax.set_yticks(range(a), [n for n in res["agents"]], fontsize=7)
    for i in range(a):
        for j in range(p):
            ax.text(j, i, f"{res['mean'][i, j]:.0f}", ha="center", va="center", fontsize=6, color="w")
    fig.colorbar(im, ax=ax, label="mean sparse return per game (both seats)")
    ax.set_title(f"{title}: {res['layout']}, {res['games_per_seat']} games per seat")
    fig.tight_layout()
    fig.savefig(paths["png"], dpi=110)
    plt.close(fig)
    return paths
