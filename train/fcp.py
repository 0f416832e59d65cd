"""Fictitious co-play: stage 1 trains N self-play seeds and keeps 4 checkpoints each (25/50/75/100% of the
budget: the partner population); stage 2 trains the FCP agent against that frozen population. Resumable:
run it again with the same arguments to continue; a finished stage 1 is reused. It ends with a report (also
written to RUN_DIR/report.md): each kept checkpoint's self-play evaluation, the FCP agent with each partner, each
stage's wall time, where the curves are.

Stage 2 starts in self-play and meets the population more and more: the chance that an episode's partner is the
learner itself falls linearly from 1 to 0 over stage 2 (default ``--fcp-self-play-mix 0,FCP_ENV_STEPS``, which
lifted the FCP agent with held-out partners above every self-play agent on cramped_room: docs/trainer.md;
``--fcp-self-play-mix 0,0`` is FCP as Strouse et al. train it, with the population only).

    python train/fcp.py --seeds 5                     # cramped_room, runs/fcp_cramped_room
    python train/fcp.py --seeds 3 --layout counter_circuit --fcp-warm-start   # the layout's budget (jaxcook.rl.budgets)

Stage 1's budget (``--total-env-steps``, ``--shaping-horizon``, ``--ent-coef``), when not given, is the layout's
(:mod:`jaxcook.rl.budgets`: the trainer's defaults on cramped_room); stage 2 inherits the shaping horizon and
entropy bonus, its steps set by ``--fcp-env-steps``.

Over several processes or hosts (jax.distributed): the same command on each, with ``--coordinator HOST0:PORT
--num-processes N --process-id I`` (or one ``srun`` task per host under SLURM); see docs/trainer.md.
"""

import argparse
import time
from pathlib import Path

from jaxcook.io.cli import positive_int, run_script
from jaxcook.rl import distributed
from jaxcook.rl.cli import add_ppo_args, add_run_args, config_from_args, steps_pair
from jaxcook.rl.fcp import evaluate_with_population, fcp_report, fcp_stage2_config, run_fcp
from jaxcook.rl.reports import print_summary


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=positive_int, default=5,
                   help="self-play seeds in the population (default: %(default)s)")
    p.add_argument("--run-dir", default=None, help="run directory (default: runs/fcp_<layout>)")
    p.add_argument("--fcp-env-steps", type=positive_int, default=3_000_000,
                   help="stage-2 budget (default: %(default)s)")
    p.add_argument("--fcp-envs", type=positive_int, default=40, help="stage-2 envs, a multiple of the population size")
    p.add_argument("--fcp-self-play-mix", type=steps_pair, default=None,
                   help="stage 2 only: START,END env steps over which the chance that an episode's partner is the "
                        "learner itself falls from 1 to 0 (default: 0,FCP_ENV_STEPS; 0,0 = the population only)")
    p.add_argument("--fcp-warm-start", action="store_true",
                   help="stage 2 starts from the population's best final checkpoint instead of a fresh init (for "
                        "layouts where an FCP agent from scratch finds no delivery: counter_circuit)")
    p.add_argument("--eval-games", type=positive_int, default=32,
                   help="games per kept checkpoint in self-play, and per partner with the FCP agent (half in each "
                        "seat) (default: %(default)s)")
    add_ppo_args(p, layout_budgets=True)
    add_run_args(p)
    args = p.parse_args(argv)
    sp = config_from_args(args)
    mix = args.fcp_self_play_mix if args.fcp_self_play_mix is not None else (0, args.fcp_env_steps)
    fcp = fcp_stage2_config(sp, args.seeds * len(sp.checkpoint_fractions), num_envs=args.fcp_envs,
                            total_env_steps=args.fcp_env_steps, checkpoint_fractions=(1.0,),
                            self_play_mix=mix)
    distributed.start(args)  # before the first JAX computation
    distributed.agree(distributed.settings(args, skip=("run_dir",)), "the command's arguments")
    run_dir = Path(args.run_dir or f"runs/fcp_{sp.layout}")
    stage1, stage2 = run_fcp(sp, fcp, args.seeds, run_dir, chunk_updates=args.chunk_updates,
                             max_updates=args.stop_after_updates, eval_games=args.eval_games,
                             warm_start=args.fcp_warm_start)
    if stage2 is None or not stage2.finished:  # --stop-after-updates: where each stage stands
        print_summary(stage1, run_dir / "stage1", "FCP stage 1")
        if stage2 is not None:
            print_summary(stage2, run_dir / "stage2", "FCP stage 2")
        elif stage1.finished and distributed.is_lead():
            print("stage 2 not started (the updates of this invocation went to stage 1): run the same command "
                  "to continue")
    elif distributed.is_lead():  # the evaluation runs on process 0's devices while the others wait
        t0 = time.time()
        with_population = evaluate_with_population(stage1, stage2, max(1, args.eval_games // 2))
        report = fcp_report(stage1, stage2, with_population, time.time() - t0, run_dir)
        (run_dir / "report.md").write_text("\n".join(report) + "\n")
        print("\n".join(report))
    distributed.barrier("end")  # no process leaves while process 0 still works


if __name__ == "__main__":
    run_script(main)
