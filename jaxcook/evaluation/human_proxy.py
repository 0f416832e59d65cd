"""The 2019 paper's human-proxy comparison: agents paired with H_proxy (a BC model of the *test* split's
humans), in both seatings, beside the published numbers.

Pairings per layout (``games`` games per seating and agent):

* ``SP+SP``: each PPO_SP seed with itself;
* ``PPO_SP+H_proxy``, ``PPO_BC+H_proxy``: each seed with H_proxy (``idx0``: the agent in seat 0);
* ``BC+H_proxy``: BC_train with H_proxy; ``BC_train+BC_train`` and ``H_proxy+H_proxy`` as references.

PPO rows average the seeds, with the standard error across seeds (as published); BC rows use one model,
with the standard error across games. BC models play as the reference BC agent (sampled, "unstuck" rule).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np

from jaxcook.agents.loading import checkpoint_paths, env_spec, load_policies
from jaxcook.agents.play import jit_play_both_seats, play_both_seats
from jaxcook.agents.policy import BCPolicy, NetworkPolicy
from jaxcook.env import EnvSpec
from jaxcook.evaluation.crossplay import EvalError
from jaxcook.evaluation.published import LAYOUT_ORDER, PUBLISHED_2019
from jaxcook.human.bc import bc_model_dir, load_bc
from jaxcook.io.provenance import provenance, run_records

PPO_ROWS = ("SP+SP", "PPO_SP+H_proxy idx0", "PPO_SP+H_proxy idx1", "PPO_BC+H_proxy idx0", "PPO_BC+H_proxy idx1")
BC_ROWS = ("BC+H_proxy idx0", "BC+H_proxy idx1", "BC_train+BC_train", "H_proxy+H_proxy")
ROWS = PPO_ROWS + BC_ROWS


def _seed_games(env_params, policy, stacked, partner, partner_params, key, games, self_play=False):
    """float32 [S, 2, games]: each seed (stacked params) with the partner (or itself), both seatings."""
    s = jax.tree.leaves(stacked)[0].shape[0]

    def one(pa, k):
        pb = pa if self_play else partner_params
        return play_both_seats(env_params, policy, pa, partner if not self_play else policy, pb, k, games)

    return jax.jit(jax.vmap(one))(stacked, jax.random.split(key, s))


def _seed_stat(returns: np.ndarray) -> tuple[float, float]:
    """Mean over seeds of each seed's mean; SE across seeds (0 with one seed)."""
    per_seed = returns.reshape(returns.shape[0], -1).mean(1)
    se = per_seed.std(ddof=1) / np.sqrt(len(per_seed)) if len(per_seed) > 1 else 0.0
    return float(per_seed.mean()), float(se)


def _game_stat(returns: np.ndarray) -> tuple[float, float]:
    r = np.asarray(returns).ravel()
    return float(r.mean()), float(r.std(ddof=1) / np.sqrt(r.size))


def _load_bc_pair(layout: str, bc_root: str | Path, stuck_time: int):
    """(BC_train policy, params, H_proxy policy, params) of one layout under ``bc_root``."""
    net_bc, bc_train, meta_tr = load_bc(bc_model_dir(bc_root, layout, "train") / "model.ckpt", layout=layout)
    net_h, h_proxy, meta_h = load_bc(bc_model_dir(bc_root, layout, "test") / "model.ckpt", layout=layout)
    return (BCPolicy(net_bc, obs=meta_tr["obs"], stuck_time=stuck_time), bc_train,
            BCPolicy(net_h, obs=meta_h["obs"], stuck_time=stuck_time), h_proxy)


def bc_pairings(layout: str, bc_root: str | Path, games: int = 100, seed: int = 0, stuck_time: int = 3,
                pair=None) -> dict:
    """The BC rows of one layout (``BC+H_proxy`` both seatings, ``BC_train+BC_train``, ``H_proxy+H_proxy``):
    ``{row: (mean, se across games)}``; the same games :func:`evaluate_layout` plays for them. ``pair``: the
    already loaded :func:`_load_bc_pair` of ``bc_root``."""
    bc_pol, bc_train, h_pol, h_proxy = pair if pair is not None else _load_bc_pair(layout, bc_root, stuck_time)
    env_params = EnvSpec(layout).params()  # the 2019 game: 400 steps, cook time 20
    keys = jax.random.split(jax.random.PRNGKey(seed), 8)
    play = lambda pa, a, pb, b, k: np.asarray(jit_play_both_seats(env_params, pa, a, pb, b, k, games))
    bc_h = play(bc_pol, bc_train, h_pol, h_proxy, keys[3])
    return {"BC+H_proxy idx0": _game_stat(bc_h[0]), "BC+H_proxy idx1": _game_stat(bc_h[1]),
            "BC_train+BC_train": _game_stat(play(bc_pol, bc_train, bc_pol, bc_train, keys[4])),
            "H_proxy+H_proxy": _game_stat(play(h_pol, h_proxy, h_pol, h_proxy, keys[5]))}


def bc_seed_spread(layouts: Sequence[str], bc_roots: Sequence[str | Path], games: int = 100, seed: int = 0,
                   log=print) -> dict:
    """The BC rows for BC models trained with different seeds (one ``train/bc.py --seed S --out ROOT`` per
    root): per layout, each root's rows and, per row, the mean over roots with the SE across roots."""
    out = {}
    for lay in layouts:
        per_root = []
        for root in bc_roots:
            log(f"[bc seeds] {lay}: {root}")
            per_root.append(bc_pairings(lay, root, games, seed))
        summary = {}
        for row in BC_ROWS:
            means = np.array([r[row][0] for r in per_root])
            se = means.std(ddof=1) / np.sqrt(len(means)) if len(means) > 1 else 0.0
            summary[row] = (float(means.mean()), float(se), float(means.min()), float(means.max()))
        out[lay] = {"roots": [str(r) for r in bc_roots], "per_root": per_root, "summary": summary}
    return out


def bc_seed_table(spread: dict) -> str:
    """Per layout and BC row: mean ± SE across BC seeds, [min, max], the published value and the ratio."""
    lines = [f"{'layout':24s} {'pairing':20s} {'seeds mean ± se':>16s} {'[min, max]':>15s} {'2019':>7s} {'ratio':>6s}"]
    for lay in [x for x in LAYOUT_ORDER if x in spread]:
        for row in BC_ROWS:
            m, se, lo, hi = spread[lay]["summary"][row]
            pm = PUBLISHED_2019[row][LAYOUT_ORDER.index(lay)][0]
            lines.append(f"{lay:24s} {row:20s} {m:9.1f} ±{se:5.1f} [{lo:6.1f},{hi:6.1f}] {pm:7.1f} {m / pm:6.2f}")
    return "\n".join(lines)


def evaluate_layout(layout: str, sp_run: str | Path, ppo_bc_run: str | Path, bc_root: str | Path,
                    games: int = 100, seed: int = 0, stuck_time: int = 3) -> dict:
    """``{pairing: (mean, se)}`` for one layout, plus the per-seed means under ``"seeds"``."""
    pair = _load_bc_pair(layout, bc_root, stuck_time)
    h_pol, h_proxy = pair[2:]
    game = EnvSpec(layout)  # the 2019 game: 400 steps, cook time 20
    env_params = game.params()
    keys = jax.random.split(jax.random.PRNGKey(seed), 8)
    out, seeds = {}, {}
    for name, run, kind in (("PPO_SP", sp_run, "sp"), ("PPO_BC", ppo_bc_run, "bc")):
        paths = checkpoint_paths([run], final_only=True)
        _, stacked, net, meta = load_policies(paths)
        if meta["layout"] != layout or meta.get("rules", "2019") != "2019":
            raise EvalError(f"{run}: trained on {meta['layout']} ({meta.get('rules')}), not {layout} (2019)")
        diff = env_spec(meta).differences(game, ("horizon", "cook_time"))
        if diff:
            raise EvalError(f"{run}: trained in another game than the 2019 one ({'; '.join(diff)})")
        pol = NetworkPolicy(net, meta["obs"])
        with_h = np.asarray(_seed_games(env_params, pol, stacked, h_pol, h_proxy, keys[0 if kind == "sp" else 1],
                                        games))
        out[f"{name}+H_proxy idx0"] = _seed_stat(with_h[:, 0])
        out[f"{name}+H_proxy idx1"] = _seed_stat(with_h[:, 1])
        seeds[f"{name}+H_proxy"] = with_h.mean(axis=2).tolist()
        if kind == "sp":
            sp = np.asarray(_seed_games(env_params, pol, stacked, None, None, keys[2], games, self_play=True))
            out["SP+SP"] = _seed_stat(sp)
            seeds["SP+SP"] = sp.mean(axis=(1, 2)).tolist()
    out.update(bc_pairings(layout, bc_root, games, seed, stuck_time, pair=pair))
    return {"results": out, "seeds": seeds, "num_seeds": {"PPO_SP": len(seeds["SP+SP"]),
                                                          "PPO_BC": len(seeds["PPO_BC+H_proxy"])},
            "runs": {"PPO_SP": str(sp_run), "PPO_BC": str(ppo_bc_run)}, "bc_root": str(bc_root)}


def compare_table(results: dict[str, dict]) -> str:
    """A text table: ours (mean ± se), published (mean ± se) and ours / published, per pairing and layout."""
    layouts = [lay for lay in LAYOUT_ORDER if lay in results]
    lines = []
    head = f"{'pairing':22s}" + "".join(f" | {lay[:22]:^30s}" for lay in layouts)
    lines += [head, f"{'':22s}" + "".join(f" | {'jaxcook':>13s} {'2019':>11s} {'ratio':>4s}" for _ in layouts),
              "-" * len(head)]
    for row in ROWS:
        cells = []
        for lay in layouts:
            m, se = results[lay]["results"][row]
            pm, pse = PUBLISHED_2019[row][LAYOUT_ORDER.index(lay)]
            cells.append(f" | {m:6.1f} ±{se:5.1f} {pm:6.1f} ±{pse:4.1f} {m / pm if pm else float('nan'):4.2f}")
        lines.append(f"{row:22s}" + "".join(cells))
    return "\n".join(lines)


def headline_checks(results: dict[str, dict]) -> dict[str, dict[str, bool]]:
    """Per layout: PPO_BC+H_proxy beats PPO_SP+H_proxy (mean of both seatings); SP+SP is above both."""
    out = {}
    for lay, res in results.items():
        r = res["results"]
        sp_h = (r["PPO_SP+H_proxy idx0"][0] + r["PPO_SP+H_proxy idx1"][0]) / 2
        bc_h = (r["PPO_BC+H_proxy idx0"][0] + r["PPO_BC+H_proxy idx1"][0]) / 2
        out[lay] = {"ppo_bc_beats_ppo_sp_with_h_proxy": bc_h > sp_h,
                    "sp_sp_above_both": r["SP+SP"][0] > max(sp_h, bc_h),
                    "bc_h_proxy_within_25pct": all(
                        abs(r[k][0] / PUBLISHED_2019[k][LAYOUT_ORDER.index(lay)][0] - 1) <= 0.25
                        for k in ("BC+H_proxy idx0", "BC+H_proxy idx1"))}
    return out


def plot_bars(results: dict[str, dict], path: str | Path) -> None:
    """Grouped bars in the style of the paper's figure: per layout, PPO_SP / PPO_BC / BC with H_proxy
    (plain: agent in seat 0, hatched: seat 1), SP+SP as a dashed line; the published values as black ticks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layouts = [lay for lay in LAYOUT_ORDER if lay in results]
    groups = [("PPO_SP+H_proxy", "#4C72B0"), ("PPO_BC+H_proxy", "#DD8452"), ("BC+H_proxy", "#55A868")]
    fig, ax = plt.subplots(figsize=(max(7.0, 2.4 * len(layouts) + 1.5), 5.0))
    width = 0.13
    for li, lay in enumerate(layouts):
        r = results[lay]["results"]
        base = li
        for gi, (g, color) in enumerate(groups):
            for si, idx in enumerate(("idx0", "idx1")):
                x = base + (gi * 2 + si - 2.5) * width
                m, se = r[f"{g} {idx}"]
                ax.bar(x, m, width, yerr=se, color=color, edgecolor="k", lw=0.5, capsize=2,
                       hatch="//" if si else None,
                       label=(f"{g} ({'seat 0' if not si else 'seat 1'})" if li == 0 else None))
                pm = PUBLISHED_2019[f"{g} {idx}"][LAYOUT_ORDER.index(lay)][0]
                ax.plot([x - width / 2, x + width / 2], [pm, pm], color="k", lw=1.6,
                        label="published (2019)" if li == 0 and gi == 0 and si == 0 else None)
        sp = r["SP+SP"][0]
        ax.plot([base - 0.45, base + 0.45], [sp, sp], color="0.3", ls="--", lw=1.2,
                label="SP+SP" if li == 0 else None)
    ax.set_xticks(range(len(layouts)))
    ax.set_xticklabels([lay.replace("_", " ") for lay in layouts])
    ax.set_ylabel("mean sparse return per 400-step game")
    ax.set_title("Agents with the human proxy H_proxy (jaxcook; black ticks: Carroll et al. 2019)", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.08), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def save_report(results: dict[str, dict], out_dir: str | Path) -> dict[str, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    checks = headline_checks(results)
    table = compare_table(results)
    lines = [table, "", "headline checks:"] + [f"  {lay}: {c}" for lay, c in checks.items()]
    (out_dir / "human_proxy.txt").write_text("\n".join(lines) + "\n")
    runs = {f"{lay}/{name}": d for lay, r in results.items() for name, d in r.get("runs", {}).items()}
    (out_dir / "human_proxy.json").write_text(json.dumps(
        {"results": results, "checks": checks, "provenance": provenance(runs=run_records(runs))}, indent=1))
    files = {"table": out_dir / "human_proxy.txt", "json": out_dir / "human_proxy.json"}
    try:
        plot_bars(results, out_dir / "human_proxy.png")
        files["png"] = out_dir / "human_proxy.png"
    except ImportError:  # plots are optional
        pass
    return files


def evaluate_all(layouts: Sequence[str], runs_root: str | Path, bc_root: str | Path, games: int = 100,
                 seed: int = 0, log=print, sp_name: str = "sp", ppo_bc_name: str = "ppo_bc") -> dict[str, dict]:
    """Every layout, from ``<runs_root>/<layout>/<sp_name>`` and ``<runs_root>/<layout>/<ppo_bc_name>``."""
    results = {}
    for lay in layouts:
        sp, bc = Path(runs_root, lay, sp_name), Path(runs_root, lay, ppo_bc_name)
        missing = [str(d) for d in (sp, bc) if not (d / "population").exists()]
        if missing:
            raise EvalError(f"{lay}: no trained agents in {missing} (train them with train/selfplay.py and "
                            "train/ppo_bc.py)")
        log(f"[human proxy] {lay}: {games} games per seating ...")
        results[lay] = evaluate_layout(lay, sp, bc, bc_root, games=games, seed=seed)
    return results
