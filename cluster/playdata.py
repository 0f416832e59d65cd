"""Play data for archetypal analysis: every member of a trained population plays games with itself; one row
per player per game with the study's four features (objects placed, onions boiled, soups plated, soups
delivered), every per-player event count, the score and the member. Writes CSV + NPZ + JSON metadata.

    python cluster/playdata.py --population runs/fcp_cramped_room/stage1 --out results/playdata/cramped_room
"""

import argparse
import time

import jax
import numpy as np

from jaxcook.agents.loading import checkpoint_paths, env_spec, load_policies
from jaxcook.agents.policy import NetworkPolicy
from jaxcook.archetypes.playdata import STUDY_FEATURES, play_table
from jaxcook.io.cli import nonnegative_int, run_script
from jaxcook.io.tables import save_table


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--population", nargs="+", required=True, help="run directories whose population/ to use")
    p.add_argument("--games", default="100,150",
                   help="games per member, or LO,HI for a random count (default: %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--out", default=None, help="output path without suffix (default: results/playdata/<layout>)")
    a = p.parse_args(argv)
    games = tuple(int(v) for v in a.games.split(","))
    games = games[0] if len(games) == 1 else games
    paths = checkpoint_paths(a.population)
    names, stacked, net, meta = load_policies(paths)
    spec = env_spec(meta)
    t0 = time.time()
    table = play_table(spec.params(), NetworkPolicy(net, meta["obs"]), stacked, names, jax.random.PRNGKey(a.seed),
                       games, horizon=spec.horizon)
    secs = time.time() - t0
    metadata = {"features": list(STUDY_FEATURES), "layout": meta["layout"], "rules": meta["rules"],
                "env": spec.to_dict(), "members": names,
                "games": a.games, "seed": a.seed, "checkpoints": [str(x) for x in paths]}
    files = save_table(table, a.out or f"results/playdata/{meta['layout']}", metadata)
    n_games = len(table["score"]) // 2
    print(f"{len(names)} members, {n_games} games, {len(table['score'])} player rows in {secs:.1f}s -> {files['csv']}")
    for f in STUDY_FEATURES:
        v = table[f]
        print(f"  {f:16s} mean {v.mean():6.2f}  sd {v.std():6.2f}  max {v.max():5.0f}")
    by_member = [table["score"][table["member"] == i].mean() for i in range(len(names))]
    print(f"  score by member: {np.round(by_member, 1).tolist()}")


if __name__ == "__main__":
    run_script(main)
