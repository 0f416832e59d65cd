"""Regenerate the zoo: train every agent of it (the project's own training scripts, budgets in
:mod:`jaxcook.zoo.recipe`), then copy each final checkpoint into the package (``jaxcook/zoo/agents/``) with its
model card (command, commit, config, env spec, scores). Resumable: every training run is, so running it again
trains only what is missing and rebuilds the cards.

    nice -n 15 python train/zoo.py                       # all five layouts -> runs/zoo, then jaxcook/zoo/agents
    python train/zoo.py --build-only --layouts cramped_room   # the cards of the runs that exist
"""

import argparse
import subprocess
import sys
import time
from pathlib import Path

from jaxcook.io.cli import run_script
from jaxcook.zoo.recipe import RECIPES, shell, training_commands

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layouts", nargs="+", default=list(RECIPES), help="layouts (default: all five)")
    p.add_argument("--runs", default="runs/zoo", help="where the training runs go (default: %(default)s)")
    p.add_argument("--train-only", action="store_true", help="train, do not build the zoo")
    p.add_argument("--build-only", action="store_true", help="build the zoo from the runs that exist")
    p.add_argument("--eval-games", type=int, default=32, help="games per pairing and seating on the cards")
    a = p.parse_args(argv)
    if not a.build_only:
        for cmd in training_commands(a.runs, a.layouts):
            t0 = time.time()
            print(f"== {shell(cmd)}", flush=True)
            r = subprocess.run([sys.executable, *cmd], cwd=ROOT)
            if r.returncode != 0:
                raise ValueError(f"{shell(cmd)} failed (exit {r.returncode})")
            print(f"== done in {time.time() - t0:.0f} s", flush=True)
    if a.train_only:
        return
    from jaxcook.zoo.build import build_zoo

    build_zoo(a.runs, a.layouts, eval_games=a.eval_games)


if __name__ == "__main__":
    run_script(main)
