"""Biased partners (HSP, Yu et al. 2023): PPO agents whose reward adds weights over their own event
counters (one of potting, fetching a needed dish, plating, serving, putting onions down while the pots are full
favoured at +--biased-scale, seed s favouring the (s mod 5)-th, and another avoided at -scale), trained with a
competent partner population that plays the rest of the game, so each learns a style of its own: only serving,
plating and putting soups down, never potting, ... One seed is one biased agent; its weights are in its
checkpoint's metadata. An evaluation set of partners that no agent trained with (docs/aa_study.md).

    python train/biased.py --population runs/fcp_cramped_room/stage1       # seeds 500-504 -> runs/biased_cramped_room
"""

import argparse

from jaxcook.agents.loading import checkpoint_paths, load_policies
from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.rl.cli import add_ppo_args, config_from_args
from jaxcook.rl.ppo import PartnerSpec
from jaxcook.rl.runs import train_population

# a biased agent learns its style against partners that already play well: 600k env steps (at 300k most still did
# little of anything), 20 envs (a multiple of the 20-member population), the biased reward always on
# (docs/aa_study.md)
BIASED_DEFAULTS = {"num_envs": 20, "total_env_steps": 600_000, "biased_reward": "hsp", "checkpoint_fractions": (1.0,)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--population", required=True, help="run directory of the partner population (its population/)")
    p.add_argument("--seeds", type=positive_int, default=5,
                   help="biased agents; seeds in a row favour each of the 5 events in turn (default: %(default)s)")
    p.add_argument("--seed-offset", type=nonnegative_int, default=500, help="first seed (default: %(default)s)")
    p.add_argument("--run-dir", default=None, help="default: runs/biased_<layout>")
    add_ppo_args(p)
    p.set_defaults(**BIASED_DEFAULTS)
    a = p.parse_args(argv)
    config = config_from_args(a)
    if config.biased_reward == "none":
        raise ValueError("--biased-reward none trains ordinary agents: use train/selfplay.py or train/fcp.py")
    paths = checkpoint_paths([a.population])
    names, params, net, meta = load_policies(paths)
    if meta["layout"] != config.layout:
        raise ValueError(f"the population was trained on {meta['layout']}, the config says {config.layout}")
    partner = PartnerSpec.of_network(net, meta["obs"], len(names))
    run_dir = a.run_dir or f"runs/biased_{config.layout}"
    seeds = range(a.seed_offset, a.seed_offset + a.seeds)
    res = train_population(config, seeds, run_dir, partner=partner, partner_params=params,
                           partner_info={"population": str(a.population), "members": names},
                           chunk_updates=a.chunk_updates, allow_finished=True, kind="biased",
                           title="biased (HSP) agents with the population")
    for (seed, _), path in sorted(res.checkpoint_paths.items()):
        print(f"seed {seed}: {path}")
    print(f"wrote {run_dir}")


if __name__ == "__main__":
    run_script(main)
