"""The BC rows of the 2019 comparison (BC+H_proxy both seatings, BC_train+BC_train, H_proxy+H_proxy) for BC
models trained with several seeds: how much of a gap to the published numbers is the luck of one BC model.

Train one set of BC models per seed first, then compare:

    for s in 1 2 3 4; do python train/bc.py --seed $s --out runs/bc_seeds/s$s; done
    python eval/bc_seeds.py --bc-roots runs/bc runs/bc_seeds/s1 runs/bc_seeds/s2 runs/bc_seeds/s3 runs/bc_seeds/s4
"""

import argparse
import json
import time
from pathlib import Path

from jaxcook.env.layouts import CLASSIC_LAYOUTS, canonical_name
from jaxcook.evaluation.human_proxy import bc_seed_spread, bc_seed_table
from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.io.provenance import provenance


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layouts", nargs="+", default=list(CLASSIC_LAYOUTS))
    p.add_argument("--bc-roots", nargs="+", required=True, help="one train/bc.py --out folder per BC seed")
    p.add_argument("--games", type=positive_int, default=100, help="games per seating (default: %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the games (default: %(default)s)")
    p.add_argument("--out", default="results/bc_seeds", help="output folder (default: %(default)s)")
    a = p.parse_args(argv)
    t0 = time.time()
    spread = bc_seed_spread([canonical_name(x) for x in a.layouts], a.bc_roots, a.games, a.seed)
    table = bc_seed_table(spread)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bc_seeds.txt").write_text(table + "\n")
    (out / "bc_seeds.json").write_text(json.dumps({**spread, "provenance": provenance(bc_roots=a.bc_roots)},
                                                  indent=1))
    print(table)
    print(f"wrote {out}/bc_seeds.txt and .json in {time.time() - t0:.0f}s")


if __name__ == "__main__":
    run_script(main)
