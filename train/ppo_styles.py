"""PPO against a pool of player-style BC partners (train them first with train/bc_styles.py). Resumable: run
again with the same arguments to continue.

    python train/ppo_styles.py                                   # pool: one model per style, block schedule
    python train/ppo_styles.py --pool skills --partner-schedule cycle    # + skill checkpoints, revisiting in turn
    python train/ppo_styles.py --pool all                        # single-BC PPO_BC (the model on every player)

Schedules (``--partner-schedule``; the study's and the alternatives it proposes): ``block`` (each partner for one
consecutive block of updates, never revisited), ``cycle`` (in turn, ``--partner-rounds`` times round the pool),
``episode`` (a partner drawn per episode per env group). With the per-episode schedule and no ``--num-envs``, the
env count is the trainer's default rounded to the nearest multiple of the pool's size (16 envs: 15 with 3
partners), since every env group plays its own partner.
"""

import argparse
import json
from pathlib import Path

from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.rl.cli import add_ppo_args, config_from_args
from jaxcook.rl.ppo import PPOConfig
from jaxcook.rl.ppo_bc import pool_num_envs, run_ppo_bc
from jaxcook.rl.reports import print_summary
from jaxcook.rl.runs import RunError
from jaxcook.styles.bc import pool_paths


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=positive_int, default=3, help="number of seeds (default: %(default)s)")
    p.add_argument("--seed-offset", type=nonnegative_int, default=0)
    p.add_argument("--styles", default="runs/bc_styles/cramped_room",
                   help="train/bc_styles.py's output (summary.json) (default: %(default)s)")
    p.add_argument("--pool", default="clusters", choices=("clusters", "skills", "loo", "all"),
                   help="which style models partner the learner (default: %(default)s)")
    p.add_argument("--run-dir", default=None, help="default: runs/styles/<layout>/<pool>_<schedule>")
    p.add_argument("--stuck-time", type=nonnegative_int, default=3,
                   help="the BC agent's unstuck rule, 0 = off (default: 3)")
    add_ppo_args(p)
    p.set_defaults(layout="cramped_room", partner_schedule="block", num_envs=None)
    for action in p._actions:
        if action.dest == "num_envs":
            action.help = (f"(default: {PPOConfig.num_envs}; with the episode schedule the nearest multiple of the "
                           "pool's size)")
    a = p.parse_args(argv)
    summary_file = Path(a.styles) / "summary.json"
    if not summary_file.exists():
        raise SystemExit(f"{summary_file} not found: train the style models first (python train/bc_styles.py)")
    summary = json.loads(summary_file.read_text())
    paths = pool_paths(summary, a.pool)
    schedule = "episode" if a.pool == "all" else a.partner_schedule
    if a.num_envs is None:
        a.num_envs = pool_num_envs(len(paths)) if schedule == "episode" else PPOConfig.num_envs
    config = config_from_args(a, layout=summary["layout"], partner_schedule=schedule)
    run_dir = a.run_dir or f"runs/styles/{config.layout}/{a.pool}_{schedule}"
    print(f"PPO vs {len(paths)} style partner(s) ({a.pool}, {schedule} schedule, {config.num_envs} envs) -> {run_dir}")
    seeds = range(a.seed_offset, a.seed_offset + a.seeds)
    try:
        result = run_ppo_bc(config, seeds, run_dir, paths, stuck_time=a.stuck_time, chunk_updates=a.chunk_updates)
    except RunError as e:
        raise SystemExit(f"error: {e}") from None
    print_summary(result, run_dir)


if __name__ == "__main__":
    run_script(main)
