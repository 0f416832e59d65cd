"""Time to a competent agent: jaxcook's default PPO vs JaxMARL's own IPPO script, wall clock with compile.

    python benchmarks/time_to_competence.py --jaxmarl-repo ~/src/JaxMARL          # 3 seeds each + the population
    python benchmarks/time_to_competence.py --no-peer --seeds 1                      # jaxcook only

Competent: the first update whose training return (sparse, cramped_room) reaches 200 while the mean over the
next 10 updates stays above 180 (:func:`jaxcook.rl.competence.first_competent`). jaxcook's curve is its
per-update training return (the mean over envs of each env's last finished game); IPPO's is what its script
logs (``returned_episode_returns``, the same statistic). Every run is a fresh process (compile included, no
cache shared), the clock starting just before the training programs are built; jaxcook runs
``train_population``'s programs as it compiles them (:func:`jaxcook.rl.runs.compile_run_ahead`) without its
checkpoint files, evaluations and plots. Seeds run one after another, then the 5-seed population as
``train/fcp.py`` stage 1 trains it (vmapped), until every seed is competent. Both run to their full budgets
(jaxcook's default config's, IPPO its config's 5M) for the final returns.

``--jaxmarl-repo PATH``: a checkout of github.com/FLAIROx/JaxMARL; its ``baselines/IPPO/ippo_ff_overcooked.py``
runs from there (``benchmarks/peers/jaxmarl_ippo_script.py``) on the installed ``jaxmarl`` (``pip install -e
".[bench]"``: the PyPI 0.2.0 release). Writes ``OUT/time_to_competence.json`` and ``OUT/curves.png``.

``--trainers`` picks what runs (default ``jaxcook,ippo``): ``ippo_jaxcook`` is the same IPPO script on jaxcook's
JaxMARL face (:mod:`jaxcook.compat.jaxmarl_env`), the one line of ``make_train`` that builds the env changed and
nothing else, seeds alternating with the script on JaxMARL's env:

    python benchmarks/time_to_competence.py --jaxmarl-repo ~/src/JaxMARL --trainers ippo,ippo_jaxcook --population 0
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.rl.competence import first_competent

HERE = Path(__file__).resolve().parent
HOLD = 10  # updates after the competent one that first_competent reads (its default)


class BenchError(ValueError):
    pass


def _overrides(pairs: list[str]) -> dict:
    """``--set KEY=VALUE`` PPO config overrides, parsed as the training scripts' flags are."""
    from jaxcook.rl.cli import set_flags

    try:
        return set_flags(pairs)
    except ValueError as e:
        raise BenchError(str(e)) from None


def _jaxcook_worker(seeds: int, seed: int, layout: str, chunk: int, max_env_steps: int | None,
                    overrides: dict) -> dict:
    from jaxcook.rl.ppo import ppo_config
    from jaxcook.rl.runs import train_curve

    overrides = {**overrides, **({"total_env_steps": max_env_steps} if max_env_steps else {})}
    cfg = ppo_config(layout=layout, **overrides)
    label = f"jaxcook seed {seed}{f'+{seeds - 1}' if seeds > 1 else ''}"

    def progress(curve):
        print(f"{label}: {curve['env_steps'][-1]:>9,d} env steps, return {min(curve['returns'][-1]):6.1f} (min over "
              f"seeds), {curve['wall_s'][-1]:6.1f} s", file=sys.stderr, flush=True)

    # train_population's programs, compiled as it compiles them (the update's two programs in two threads while
    # init compiles and runs), without its checkpoint files, evaluations and plots
    run = train_curve(cfg, range(seed, seed + seeds), chunk_updates=chunk, on_chunk=progress)
    return run | {"config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(cfg).items()}}


def _ippo_worker(repo: str, seed: int, layout: str, max_env_steps: int | None, env: str = "jaxmarl",
                 stop: bool = False) -> dict:
    sys.path.insert(0, str(HERE))
    from peers.jaxmarl_ippo_script import run_ippo_script

    def competent(steps, rets, wall):  # competent, with the updates after it that the rule reads
        c = first_competent(steps, rets, wall)
        return c is not None and len(rets) > c.update + HOLD

    def progress(rec):
        if rec[1] % (2048 * 50) == 0:
            print(f"IPPO ({env} env) seed {seed}: {rec[1]:>9,d} env steps, return {rec[2]:6.1f}", file=sys.stderr,
                  flush=True)

    return run_ippo_script(repo, layout, seed, total_timesteps=max_env_steps, progress=progress, env=env,
                           stop_when_competent=competent if stop else None)


TRAINERS = ("jaxcook", "ippo", "ippo_jaxcook")
LABELS = {"jaxcook": "jaxcook (default PPO, 1 seed)", "ippo": "JaxMARL IPPO script (1 seed)",
          "ippo_jaxcook": "JaxMARL IPPO script on jaxcook's env (1 seed)",
          "population": "jaxcook population (5 seeds vmapped, worst seed)"}


def _trainers(v: str) -> tuple[str, ...]:
    out = tuple(dict.fromkeys(x.strip() for x in v.split(",") if x.strip()))
    bad = [x for x in out if x not in TRAINERS]
    if bad or not out:
        raise argparse.ArgumentTypeError(f"expected a comma-separated subset of {','.join(TRAINERS)}, got {v!r}")
    return out


def _spawn(args: list[str], out: Path) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), *args, "--worker-out", str(out)]
    r = subprocess.run(cmd, env=os.environ | {"JAX_ENABLE_COMPILATION_CACHE": "false"})
    if r.returncode != 0 or not out.exists():
        raise BenchError(f"a benchmark run failed (exit {r.returncode}): {' '.join(args)}")
    return json.loads(out.read_text())


def _summary(run: dict) -> dict:
    per = np.asarray(run["returns"], np.float64)  # IPPO: [updates]; jaxcook: [updates, seeds]
    out = {}
    if per.ndim == 2 and per.shape[1] > 1:  # the population: when each seed became competent, and all of them
        each = [first_competent(run["env_steps"], per[:, j], run["wall_s"]) for j in range(per.shape[1])]
        out["each_seed_competent_s"] = [None if c is None else c.wall_s for c in each]
        out["every_seed_competent_s"] = None if None in each else max(c.wall_s for c in each)
    rets = per.min(1) if per.ndim == 2 else per  # a population's curve: its worst seed
    comp = first_competent(run["env_steps"], rets, run["wall_s"])
    stopped = bool(run.get("stopped"))  # --stop-when-competent: no final return (the budget was not trained)
    return out | {"competent": None if comp is None else vars(comp), "stopped": stopped,
                  "final_return": None if stopped else float(np.mean(rets[-10:])),
                  "total_wall_s": run["total_wall_s"], "env_steps": run["env_steps"][-1],
                  "env_steps_per_s": run["env_steps"][-1] / run["total_wall_s"]}


def _median(xs):
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else None


def _plot(runs: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    colours = {"jaxcook": "tab:blue", "ippo": "tab:orange", "ippo_jaxcook": "tab:red", "population": "tab:green"}
    for name, items in runs.items():
        for k, run in enumerate(items):
            rets = np.asarray(run["returns"], np.float64)
            rets = rets.min(1) if rets.ndim == 2 else rets
            label = LABELS[name]
            ax.plot(run["wall_s"], rets, color=colours[name], lw=1.2, alpha=0.85, label=label if k == 0 else None)
    ax.axhline(200, color="grey", ls="--", lw=0.8)
    ax.set_xlabel("wall clock, compile included (s)")
    ax.set_ylabel("training return (sparse)")
    ax.set_title("time to competence on cramped_room")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--jaxmarl-repo", default=None, help="a checkout of the JaxMARL repository (its IPPO script)")
    p.add_argument("--no-peer", action="store_true", help="jaxcook only")
    p.add_argument("--trainers", type=_trainers, default=("jaxcook", "ippo"),
                   help="what runs, seeds alternating: jaxcook (its default PPO), ippo (JaxMARL's IPPO script), "
                        "ippo_jaxcook (the script on jaxcook's JaxMARL face) (default: jaxcook,ippo)")
    p.add_argument("--seeds", type=positive_int, default=3, help="seeds per trainer (default: %(default)s)")
    p.add_argument("--population", type=nonnegative_int, default=5,
                   help="seeds of the vmapped population run (0: none; default: %(default)s)")
    p.add_argument("--layout", default="cramped_room")
    p.add_argument("--chunk-updates", type=positive_int, default=10,
                   help="jaxcook updates between reads of its returns (the curve's resolution; default: %(default)s)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a jaxcook PPO config field other than its default (repeatable), e.g. --set hidden=64,64")
    p.add_argument("--max-env-steps", type=positive_int, default=None,
                   help="cut both budgets to this many env steps (default: each trainer's own)")
    p.add_argument("--stop-when-competent", action="store_true",
                   help="the IPPO runs stop once competent (the config and its schedules unchanged; no final return)")
    p.add_argument("--out", default="benchmarks/results/time_to_competence")
    p.add_argument("--worker", choices=TRAINERS, default=None, help=argparse.SUPPRESS)
    p.add_argument("--worker-seed", type=nonnegative_int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--worker-seeds", type=positive_int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--worker-out", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.worker and not a.worker_out:
        raise BenchError("--worker is internal (a run of the benchmark in its own process)")
    if a.worker:
        if a.worker == "jaxcook":
            res = _jaxcook_worker(a.worker_seeds, a.worker_seed, a.layout, a.chunk_updates, a.max_env_steps,
                                  _overrides(a.set))
        else:
            res = _ippo_worker(a.jaxmarl_repo, a.worker_seed, a.layout, a.max_env_steps,
                               env="jaxcook" if a.worker == "ippo_jaxcook" else "jaxmarl", stop=a.stop_when_competent)
        Path(a.worker_out).write_text(json.dumps(res))
        return
    trainers = tuple(t for t in a.trainers if not (a.no_peer and t.startswith("ippo")))
    if not trainers and not a.population:
        raise BenchError("nothing to run: --trainers has only peers and --no-peer is given, and --population 0")
    if any(t.startswith("ippo") for t in trainers):
        if not a.jaxmarl_repo:
            raise BenchError("--jaxmarl-repo PATH (a checkout of github.com/FLAIROx/JaxMARL), or --no-peer")
        sys.path.insert(0, str(HERE))
        from peers.jaxmarl_ippo_script import read_config, script_source

        read_config(a.jaxmarl_repo)  # the script and its config are there, before anything runs
        if "ippo_jaxcook" in trainers:
            script_source(a.jaxmarl_repo, "jaxcook")  # and its env line, to be changed
    _overrides(a.set)  # a bad --set fails here, before anything runs
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    common = ["--layout", a.layout, "--chunk-updates", str(a.chunk_updates)] + [f"--set={x}" for x in a.set]
    common += ["--max-env-steps", str(a.max_env_steps)] if a.max_env_steps else []
    runs: dict[str, list] = {"jaxcook": [], "ippo": [], "ippo_jaxcook": [], "population": []}
    for s in range(a.seeds):
        for t in trainers:
            peer = ["--jaxmarl-repo", a.jaxmarl_repo] if t.startswith("ippo") else []
            peer += ["--stop-when-competent"] if t.startswith("ippo") and a.stop_when_competent else []
            runs[t].append(_spawn(["--worker", t, "--worker-seed", str(s), *peer, *common], out / f"{t}_seed{s}.json"))
    if a.population:
        runs["population"].append(_spawn(["--worker", "jaxcook", "--worker-seeds", str(a.population), *common],
                                         out / "population.json"))
    result = {"layout": a.layout, "criterion": "return >= 200, mean of the next 10 updates > 180", "runs": {}}
    for name, items in runs.items():
        rows = [_summary(r) for r in items]
        if not rows:
            continue
        result["runs"][name] = {
            "per_seed": rows, "config": items[0]["config"],
            "median_competent_s": _median([r["competent"] and r["competent"]["wall_s"] for r in rows]),
            "median_competent_env_steps": _median([r["competent"] and r["competent"]["env_steps"] for r in rows]),
            "median_final_return": _median([r["final_return"] for r in rows]),
            "median_env_steps_per_s": _median([r["env_steps_per_s"] for r in rows])}
    jc, ip, ij = (result["runs"].get(k) for k in ("jaxcook", "ippo", "ippo_jaxcook"))
    if jc and ip and jc["median_competent_s"] and ip["median_competent_s"]:
        result["ratio_competent_s"] = ip["median_competent_s"] / jc["median_competent_s"]
    if ij and ip and ij["median_competent_s"] and ip["median_competent_s"]:
        result["ratio_ippo_env_competent_s"] = ip["median_competent_s"] / ij["median_competent_s"]
    (out / "time_to_competence.json").write_text(json.dumps(result | {"curves": runs}, indent=1))
    try:
        _plot({k: v for k, v in runs.items() if v}, out / "curves.png")
    except ImportError:
        pass
    for name, r in result["runs"].items():
        comp = [x["competent"] for x in r["per_seed"]]
        print(f"{name:10s} competent at " + ", ".join(
            "never" if c is None else f"{c['env_steps']:,} env steps / {c['wall_s']:.1f} s" for c in comp)
            + f"; median {r['median_competent_s']} s; final return "
            + ("n/a (stopped when competent)" if r["median_final_return"] is None
               else f"{r['median_final_return']:.1f}")
            + "; "
            f"{r['median_env_steps_per_s']:,.0f} env-steps/s over the whole run")
    if "ratio_competent_s" in result:
        print(f"jaxcook competent x{result['ratio_competent_s']:.2f} sooner than the IPPO script (median wall clock)")
    if "ratio_ippo_env_competent_s" in result:
        print(f"the IPPO script competent x{result['ratio_ippo_env_competent_s']:.2f} sooner on jaxcook's env than on "
              "JaxMARL's (median wall clock)")
    print(f"written: {out / 'time_to_competence.json'}, {out / 'curves.png'}")


if __name__ == "__main__":
    run_script(main, compile_cache=False)  # it times compiles
