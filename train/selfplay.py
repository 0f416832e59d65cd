"""Train self-play PPO agents (one per seed, vmapped together) on one layout; resumable. Ends with each kept
checkpoint's self-play evaluation (seed x 25/50/75/100%), the training time and where the curve is.

    python train/selfplay.py --layout cramped_room --seeds 5 --run-dir runs/sp_cramped

Over several processes or hosts (jax.distributed; the same command on each, process 0 writes the run):

    python train/selfplay.py --seeds 4 --coordinator HOST0:12345 --num-processes 2 --process-id 0   # on HOST0
    python train/selfplay.py --seeds 4 --coordinator HOST0:12345 --num-processes 2 --process-id 1   # on HOST1

Under SLURM, ``srun python train/selfplay.py --seeds 4`` (one task per host) needs none of the three flags.
"""

import argparse

from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.rl import distributed
from jaxcook.rl.cli import add_ppo_args, add_run_args, config_from_args
from jaxcook.rl.reports import print_summary
from jaxcook.rl.runs import train_population


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=positive_int, default=1, help="number of seeds (default: %(default)s)")
    p.add_argument("--seed-offset", type=nonnegative_int, default=0, help="first seed (default: %(default)s)")
    p.add_argument("--run-dir", default=None, help="run directory (default: runs/selfplay_<layout>)")
    p.add_argument("--eval-games", type=positive_int, default=32,
                   help="self-play games per kept checkpoint for its evaluation (default: %(default)s)")
    add_ppo_args(p, layout_budgets=True)
    add_run_args(p)
    args = p.parse_args(argv)
    config = config_from_args(args)
    distributed.start(args)  # before the first JAX computation
    distributed.agree(distributed.settings(args, skip=("run_dir",)), "the command's arguments")
    run_dir = args.run_dir or f"runs/selfplay_{config.layout}"
    seeds = range(args.seed_offset, args.seed_offset + args.seeds)
    # run again to continue; a finished run is reported from its kept checkpoints
    result = train_population(config, seeds, run_dir, chunk_updates=args.chunk_updates, eval_games=args.eval_games,
                              max_updates=args.stop_after_updates, allow_finished=True)
    print_summary(result, run_dir, "self-play")
    distributed.barrier("end")  # no process leaves while process 0 still writes


if __name__ == "__main__":
    run_script(main)
