"""PPO_BC: PPO trained with a frozen behaviour-cloned human model as partner (train the BC models first with
train/bc.py). Resumable: run again with the same arguments to continue.

    python train/ppo_bc.py --layout cramped_room --seeds 3           # partner: runs/bc/cramped_room/train
    python train/ppo_bc.py --layout counter_circuit --total-env-steps 3000000 --shaping-horizon 1500000

By default the learner starts in self-play and meets the BC partner more and more (the chance of a self-play
episode falls from 1 to 0 over the run); with the BC partner alone (``--self-play-mix 0,0``) PPO_BC loses to
PPO_SP with H_proxy on coordination_ring (docs/human_data.md).
"""

import argparse

from jaxcook.human.bc import bc_model_dir
from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.rl.cli import add_ppo_args, config_from_args
from jaxcook.rl.ppo_bc import run_ppo_bc
from jaxcook.rl.reports import print_summary


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=positive_int, default=1, help="number of seeds (default: %(default)s)")
    p.add_argument("--seed-offset", type=nonnegative_int, default=0, help="first seed (default: %(default)s)")
    p.add_argument("--run-dir", default=None, help="run directory (default: runs/ppo_bc_<layout>)")
    p.add_argument("--bc", nargs="+", default=None,
                   help="BC partner checkpoint(s) (default: <bc-root>/<layout>/train/model.ckpt)")
    p.add_argument("--bc-root", default="runs/bc", help="where train/bc.py put the models (default: %(default)s)")
    p.add_argument("--stuck-time", type=nonnegative_int, default=3,
                   help="the BC agent's unstuck rule, 0 = off (default: 3)")
    add_ppo_args(p, warm_up=True, layout_budgets=True)
    args = p.parse_args(argv)
    config = config_from_args(args)
    bc = args.bc or [str(bc_model_dir(args.bc_root, config.layout, "train") / "model.ckpt")]
    run_dir = args.run_dir or f"runs/ppo_bc_{config.layout}"
    seeds = range(args.seed_offset, args.seed_offset + args.seeds)
    result = run_ppo_bc(config, seeds, run_dir, bc, stuck_time=args.stuck_time, chunk_updates=args.chunk_updates)
    print_summary(result, run_dir)


if __name__ == "__main__":
    run_script(main)
