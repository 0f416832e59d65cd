"""Player-style features of the 2019 human trials (every player of every trial, both splits, five layouts),
and optionally of agents' games, in one table; plus the per-layout normaliser fitted on the people.

    python cluster/features.py                                  # -> results/styles/human.{csv,npz,json}
    python cluster/features.py --agents runs/fcp_cramped_room/stage1 --games 50

Agents (``--agents``: run directories with a population/) play ``--games`` games with themselves on their
layout (or with ``--partner-bc``, e.g. H_proxy, keeping the agent's rows); their rows land in the same table
(source = the checkpoint's name), normalised with the people's ranges.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.styles.features import RAW_FEATURES, StyleNormalizer, StyleTable, human_styles, save_style_table


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--splits", default="train,test", help="human-data splits to read (default: %(default)s)")
    p.add_argument("--agents", nargs="*", default=[], help="run directories whose population/ plays too")
    p.add_argument("--games", type=positive_int, default=50, help="games per agent (default: %(default)s)")
    p.add_argument("--partner-bc", default=None, help="agents play with this BC model (e.g. H_proxy) instead of "
                   "themselves; only the agent's seat is kept")
    p.add_argument("--horizon", type=positive_int, default=None,
                   help="steps per agent game (default: the horizon the agents were trained with)")
    p.add_argument("--assign", default=None, help="a cluster/styles.py clusters.json: print which style each "
                   "source's players fall in")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--out", default="results/styles/human", help="output path without suffix (default: %(default)s)")
    a = p.parse_args(argv)
    t0 = time.time()
    human = human_styles(a.splits.split(","))
    print(f"{len(human)} human players ({len(human) // 2} trials) in {time.time() - t0:.1f}s")
    normalizer = StyleNormalizer.fit(human)
    table = human
    if a.agents:
        from jaxcook.styles.features import agent_style_table

        table = StyleTable.concat([human, agent_style_table(a.agents, a.games, a.horizon, a.seed, a.partner_bc)])
    files = save_style_table(table, a.out, {"splits": a.splits, "agents": a.agents, "games": a.games})
    Path(a.out).with_suffix(".normalizer.json").write_text(json.dumps(normalizer.to_json(), indent=1))
    print(f"-> {files['csv']} ({len(table)} rows), normaliser {Path(a.out).with_suffix('.normalizer.json')}")
    print(f"{'feature':26s}" + "".join(f"{lay[:12]:>13s}" for lay in normalizer.layouts))
    for i, name in enumerate(RAW_FEATURES):
        means = [human.raw[human.layout == lay, i].mean() for lay in normalizer.layouts]
        print(f"{name:26s}" + "".join(f"{m:13.3f}" for m in means))
    print(f"{'score':26s}"
          + "".join(f"{np.mean(human.score[human.layout == lay]):13.1f}" for lay in normalizer.layouts))
    if a.assign:
        from jaxcook.styles.clusters import assign_clusters

        labels, _ = assign_clusters(a.assign, table)
        k = int(labels.max()) + 1
        print(f"share of each source's players per style cluster ({a.assign}):")
        print(f"{'source':40s}" + "".join(f"{c:>8d}" for c in range(k)))
        for src in dict.fromkeys(table.source.tolist()):
            m = table.source == src
            print(f"{src[:40]:40s}" + "".join(f"{np.mean(labels[m] == c):8.2f}" for c in range(k)))


if __name__ == "__main__":
    run_script(main)
