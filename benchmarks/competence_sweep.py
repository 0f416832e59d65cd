"""Env steps to competence of PPO configs: each given config's seeds trained together (vmapped), cut early.

    python benchmarks/competence_sweep.py                                    # the default config, seeds 0-2
    python benchmarks/competence_sweep.py --set gamma=0.99 --set total_env_steps=1000000 --seed-offset 3

Competent: the first update whose training return (sparse, each env's last finished game) reaches 200 while the
mean over the next 10 updates stays above 180 (:func:`jaxcook.rl.competence.first_competent`), per seed. The run
stops after the chunk that reaches ``--cut-env-steps`` (the config's budget, and with it the learning-rate and
shaping schedules, unchanged), so a row costs a fraction of a full run; env steps are the deterministic measure
(the wall clock here is a shared-core one, seeds vmapped). Prints one JSON line per run and appends it to
``--out`` (the sweep table of docs/trainer.md was measured this way, 3 seeds per row).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.rl.competence import first_competent


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a PPO config field other than its default (repeatable), e.g. --set gamma=0.98")
    p.add_argument("--seeds", type=positive_int, default=3, help="seeds trained together (default: %(default)s)")
    p.add_argument("--seed-offset", type=nonnegative_int, default=0, help="the first seed (default: %(default)s)")
    p.add_argument("--layout", default="cramped_room")
    p.add_argument("--cut-env-steps", type=positive_int, default=480_000,
                   help="stop once this many env steps per seed are trained (default: %(default)s)")
    p.add_argument("--label", default=None, help="the row's name in the output (default: the --set pairs)")
    p.add_argument("--out", default="benchmarks/results/competence_sweep.jsonl")
    a = p.parse_args(argv)
    from jaxcook.rl.cli import set_flags
    from jaxcook.rl.ppo import ppo_config
    from jaxcook.rl.runs import train_curve

    cfg = ppo_config(layout=a.layout, **set_flags(a.set))  # a bad --set: one line, before anything runs
    seeds = list(range(a.seed_offset, a.seed_offset + a.seeds))
    run = train_curve(cfg, seeds, stop_env_steps=a.cut_env_steps,
                      on_chunk=lambda c: print(f"{c['env_steps'][-1]:>9,d} env steps, returns "
                                               + " ".join(f"{x:5.1f}" for x in c["returns"][-1]),
                                               file=sys.stderr, flush=True))
    per_seed = [[r[j] for r in run["returns"]] for j in range(len(seeds))]
    comp = [first_competent(run["env_steps"], r, run["wall_s"]) for r in per_seed]
    row = {"label": a.label or (" ".join(a.set) or "default"), "set": a.set, "layout": a.layout, "seeds": seeds,
           "competent_env_steps": [None if c is None else c.env_steps for c in comp],
           "return_at_cut": [r[-1] for r in per_seed], "env_steps": run["env_steps"][-1],
           "wall_s": round(run["total_wall_s"], 1)}
    line = json.dumps(row)
    print(line)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("a") as f:
        f.write(line + "\n")


if __name__ == "__main__":
    run_script(main, compile_cache=False)  # it times compiles
