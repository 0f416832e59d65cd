"""Re-run a study's documented chain at full budget and compare its numbers with the recorded ones.

    python benchmarks/study_check.py styles            # docs/styles_study.md's commands, in runs/study_check/styles
    python benchmarks/study_check.py human_data        # docs/human_data.md's: the 2019 comparison and the BC seeds
    python benchmarks/study_check.py aa                # docs/aa_study.md's first block: the main job to the two sets
    python benchmarks/study_check.py styles --fresh results/styles_study/cramped_room/styles_study.json  # compare only

Each command of the page's ``## Commands`` blocks (every value of a ``for`` loop) runs as written, in a scratch
working directory (``--workdir``; the runs are resumable, so an interrupted check continues), with this Python.
Then every number of the results JSON the page cites (``benchmarks/results/``) is printed beside the fresh one,
with the noise band (``jaxcook.evaluation.study_check``: 3 combined standard errors, at least 5% or 2 points), and
the run configs that differ between the two; any number beyond its band, or missing, exits with status 1.
Run it under ``nice``: the styles chain trains 12 PPO runs, the 2019 comparison 10 (tens of minutes each way on
two shared cores).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from jaxcook.evaluation.study_check import compare, config_changes, expand, format_rows, numbers, page_commands
from jaxcook.io.cli import run_script

REPO = Path(__file__).resolve().parents[1]
# study: (page, code blocks of its Commands section to run, [(fresh results file, recorded file, kind)])
STUDIES = {
    "styles": ("styles_study.md", 2, [("results/styles_study/cramped_room/styles_study.json",
                                       "benchmarks/results/styles_study_cramped_room.json", "styles")]),
    "human_data": ("human_data.md", 2, [("results/human_proxy_spmix/human_proxy.json",
                                         "benchmarks/results/human_proxy.json", "human_proxy"),
                                        ("results/bc_seeds/bc_seeds.json", "benchmarks/results/bc_seeds.json",
                                         "bc_seeds")]),
    # the page's first block (its second adds the style-pool agent, trained by the style study): the AA agents and
    # their baselines, pooled over the two sets
    "aa": ("aa_study.md", 1, [("results/aa_study_sets/sets.json", "benchmarks/results/aa_study_sets.json", "aa_sets")]),
}


def run_chain(page: Path, blocks: int, workdir: Path) -> None:
    workdir.mkdir(parents=True, exist_ok=True)
    for line in page_commands(page, blocks):
        for argv in expand(line):
            cmd = [sys.executable, str(REPO / argv[1]), *argv[2:]]
            t0 = time.time()
            print(f"[study check] $ {' '.join(argv)}", flush=True)
            done = subprocess.run(cmd, cwd=workdir)
            if done.returncode:
                raise SystemExit(f"error: `{' '.join(argv)}` failed (status {done.returncode}) in {workdir}")
            print(f"[study check] {time.time() - t0:.0f}s", flush=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", choices=sorted(STUDIES))
    p.add_argument("--workdir", default=None, help="where the chain runs (default: runs/study_check/<study>)")
    p.add_argument("--fresh", nargs="+", default=None,
                   help="compare these results files instead of running the chain (in the study's order)")
    a = p.parse_args(argv)
    page, blocks, files = STUDIES[a.study]
    workdir = Path(a.workdir or f"runs/study_check/{a.study}").resolve()
    if a.fresh is None:
        run_chain(REPO / "docs" / page, blocks, workdir)
        fresh_files = [workdir / f for f, _, _ in files]
    else:
        if len(a.fresh) != len(files):
            raise SystemExit(f"error: --fresh takes {len(files)} file(s) for {a.study}: "
                             + ", ".join(f for f, _, _ in files))
        fresh_files = [Path(f) for f in a.fresh]
    bad = 0
    for fresh_file, (_, recorded_file, kind) in zip(fresh_files, files):
        if not fresh_file.exists():
            raise SystemExit(f"error: {fresh_file} not found (did the chain run?)")
        rec = json.loads((REPO / recorded_file).read_text())
        new = json.loads(fresh_file.read_text())
        rows = compare(numbers(kind, rec), numbers(kind, new))
        print(f"\n== {recorded_file} (recorded, commit {(rec.get('provenance') or {}).get('commit')}) vs {fresh_file} "
              f"(fresh, commit {(new.get('provenance') or {}).get('commit')})")
        print(format_rows(rows))
        for change in config_changes(rec, new):
            print(f"config changed: {change}")
        bad += sum(not r["ok"] for r in rows)
    if bad:
        raise SystemExit(f"DRIFT: {bad} number(s) beyond the noise band or missing; update the page from a fresh "
                         "run, or find what changed")
    print("\nall numbers within the noise band")


if __name__ == "__main__":
    run_script(main)
