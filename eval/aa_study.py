"""The AA study (seed 000): the AA agent (each rule) against self-play PPO, PPO_BC, FCP and random, each paired
with partners it never trained with: the human proxy, held-out self-play seeds, and the held-out checkpoints
nearest each archetype. Mean/SD/SE/CoV per agent, paired Wilcoxon tests, cooperation measures; table, JSON, plot.

    python eval/aa_study.py --coop runs/coop_cramped_room/coop.json --sp runs/fcp_cramped_room/stage1 \\
        --ppo-bc runs/hp/cramped_room/ppo_bc_spmix --fcp runs/fcp_cramped_room/stage2 \\
        --heldout runs/heldout_cramped_room --h-proxy runs/bc/cramped_room/test/model.ckpt
"""

import argparse
import json
import time

import jax
import numpy as np

from jaxcook.agents.loading import checkpoint_paths, env_spec, load_policies
from jaxcook.agents.policy import BCPolicy, NetworkPolicy, RandomPolicy
from jaxcook.archetypes.coop import closest_members, coop_model_path, coop_model_paths, load_aa_agent
from jaxcook.archetypes.playdata import play_table
from jaxcook.evaluation.aa_study import (
    diagnose,
    format_diagnosis,
    format_table,
    partner_weights,
    run_study,
    save_study,
)
from jaxcook.human.bc import load_bc
from jaxcook.io.cli import nonnegative_int, positive_int, run_script
from jaxcook.io.provenance import provenance, run_records


def _net_entry(run_dirs, final_only=True):
    names, stacked, net, meta = load_policies(checkpoint_paths(run_dirs, final_only=final_only))
    return names, (NetworkPolicy(net, meta["obs"]), stacked), meta


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--coop", required=True, help="coop.json from train/coop.py")
    p.add_argument("--sp", nargs="+", required=True, help="self-play run(s): their final checkpoints are agents")
    p.add_argument("--ppo-bc", nargs="*", default=[], help="PPO_BC run(s)")
    p.add_argument("--fcp", nargs="*", default=[], help="FCP stage-2 run(s)")
    p.add_argument("--heldout", nargs="+", required=True, help="self-play run(s) no agent trained with")
    p.add_argument("--h-proxy", default=None, help="the human-proxy BC model (H_proxy)")
    p.add_argument("--biased", nargs="*", default=[],
                   help="biased (HSP) self-play run(s): their final checkpoints are a partner group")
    p.add_argument("--style-pool", nargs="*", default=[], help="seed 001's PPO against the style pool (run dirs)")
    p.add_argument("--no-diagnosis", action="store_true",
                   help="skip each cooperative model alone and the oracle (the diagnosis table)")
    p.add_argument("--rules", default="mix,sample",
                   help="AA agent variants, RULE or RULE:SHARPEN (the weights raised to SHARPEN): the default agent "
                        "(mix, weights squared) and the paper's rule (sample) by default; also ema, hysteresis")
    p.add_argument("--games", type=positive_int, default=20,
                   help="games per (agent, partner, seat) (default: %(default)s)")
    p.add_argument("--weight-games", type=positive_int, default=16,
                   help="games per partner and seat with the generalist behind the oracle's partner weights "
                        "(default: %(default)s)")
    p.add_argument("--near-games", type=positive_int, default=20,
                   help="self-play games per held-out checkpoint for the partners nearest each archetype "
                        "(default: %(default)s)")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--out", default="results/aa_study")
    a = p.parse_args(argv)
    t0 = time.time()
    agents = {}
    for spec in a.rules.split(","):
        rule, *opts = spec.split(":")
        try:
            options = {"sharpen": float(opts[0])} if opts and opts[0] else {}
            if len(opts) > 1:
                options["trust"] = int(opts[1])
            if len(opts) > 2 or not rule:
                raise ValueError
        except ValueError:
            raise ValueError(f"--rules: {spec!r} is RULE, RULE:SHARPEN or RULE:SHARPEN:TRUST (e.g. mix:3, mix:2:100)"
                             ) from None
        agent, params = load_aa_agent(a.coop, rule=rule, **options)
        agents[f"AA ({spec})"] = (agent, jax.tree.map(lambda x: x[None], params))
    _, agents["PPO_SP"], meta = _net_entry(a.sp)
    if a.ppo_bc:
        _, agents["PPO_BC"], _ = _net_entry(a.ppo_bc)
    if a.fcp:
        _, agents["FCP"], _ = _net_entry(a.fcp)
    if a.style_pool:
        _, agents["style pool"], _ = _net_entry(a.style_pool)
    agents["random"] = (RandomPolicy(), ())
    coop = json.loads(open(a.coop).read())
    models = []
    if not a.no_diagnosis:  # each cooperative model alone, for the diagnosis
        _, stacked, net, cmeta = load_policies(coop_model_paths(a.coop, coop))
        for i, m in enumerate(coop["models"]):
            name = f"model: {m.get('name', f'archetype{i}')}"
            agents[name] = (NetworkPolicy(net, cmeta["obs"]), jax.tree.map(lambda x, i=i: x[i:i + 1], stacked))
            models.append(name)
    env_params = env_spec(meta).params()
    groups = {}
    names, held, hmeta = _net_entry(a.heldout, final_only=False)
    groups["held-out seeds"] = held
    # the held-out checkpoints nearest each archetype, by their own self-play features
    table = play_table(env_params, held[0], held[1], names, jax.random.PRNGKey(a.seed + 1), games=a.near_games)
    k_pop = len(coop["archetypes"]) - (coop.get("human_archetype") is not None)
    near, _ = closest_members(table, coop["features"], np.asarray(coop["archetypes"])[:k_pop])
    groups["near archetypes"] = (held[0], jax.tree.map(lambda x: x[np.asarray(near)], held[1]))
    print(f"held-out partners nearest each archetype: {[names[i] for i in near]}")
    if a.h_proxy:
        net, hp, m = load_bc(a.h_proxy, layout=meta["layout"])
        groups["H_proxy"] = (BCPolicy(net, obs=m["obs"]), jax.tree.map(lambda x: x[None], hp))
    if a.biased:
        _, groups["biased (HSP)"], _ = _net_entry(a.biased)
    res = run_study(env_params, agents, groups, jax.random.PRNGKey(a.seed), games=a.games)
    if models:  # the oracle knows each partner's weights as the generalist (the models' warm start) sees them
        if coop.get("init"):
            _, gen_params, gnet, gmeta = load_policies([coop_model_path(a.coop, coop["init"])])
            gen = NetworkPolicy(gnet, gmeta["obs"])
        else:  # cooperative models trained before the warm start: the first self-play agent sees the partners
            gen, gen_params = agents["PPO_SP"]
        weights = partner_weights(env_params, gen, jax.tree.map(lambda x: x[0], gen_params), groups,
                                  np.asarray(coop["archetypes"]), jax.random.PRNGKey(a.seed + 2),
                                  games=a.weight_games, stays=coop.get("archetype_stays"))
        aa_names = [n for n in agents if n.startswith("AA (")]
        res["diagnosis"] = diagnose(res, weights, models, aa_names)
        res["partner_weights"] = {g: w.tolist() for g, w in weights.items()}
    runs = {**{f"coop_{m.get('name', i)}": m["run_dir"] for i, m in enumerate(coop["models"]) if "run_dir" in m},
            **{f"sp{i}": d for i, d in enumerate(a.sp)},
            **{f"ppo_bc{i}": d for i, d in enumerate(a.ppo_bc)}, **{f"fcp{i}": d for i, d in enumerate(a.fcp)},
            **{f"heldout{i}": d for i, d in enumerate(a.heldout)}, **{f"biased{i}": d for i, d in enumerate(a.biased)},
            **{f"style_pool{i}": d for i, d in enumerate(a.style_pool)}}
    res["provenance"] = provenance(runs=run_records(runs), coop=coop.get("recipe"))
    files = save_study(res, a.out)
    print(format_table(res))
    if models:
        print("\nwhere the points go (each model alone, the oracle, the AA rules):")
        print(format_diagnosis(res["diagnosis"], models))
    print(f"wrote {', '.join(map(str, files.values()))} in {time.time() - t0:.0f}s")


if __name__ == "__main__":
    run_script(main)
