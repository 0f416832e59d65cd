"""Run by tests/test_sharding.py in a fresh process with 2 CPU host devices: sharded vs one-device training."""

import json
import sys
import tempfile

import jax
import numpy as np

from jaxcook.rl.ppo import ppo_config
from jaxcook.rl.runs import train_population

cfg = ppo_config(layout="\n".join(("XXPXX", "O1  S", "XXD2X", "XXXXX")), num_envs=8, rollout_len=50, horizon=100,
                 total_env_steps=8 * 50 * 6, num_minibatches=4, hidden=(16,), cook_time=3,
                 checkpoint_fractions=(1.0,))
out = {"devices": len(jax.devices())}
for name, seeds in (("seeds", [0, 1]), ("envs", [0])):
    results = {}
    for shard in (False, True):
        with tempfile.TemporaryDirectory() as d:
            logs = []
            r = train_population(cfg, seeds, d, chunk_updates=3, eval_games=4, shard=shard, log=logs.append)
            results[shard] = (jax.tree.map(np.asarray, r.params), r.metrics["episode_return"], logs)
    diff = max(float(np.max(np.abs(a - b))) for a, b in zip(jax.tree.leaves(results[False][0]),
                                                             jax.tree.leaves(results[True][0])))
    out[name] = {"max_param_diff": diff,
                 "returns_equal": bool(np.array_equal(results[False][1], results[True][1])),
                 "sharded_log": [m for m in results[True][2] if m.startswith("sharding")]}
print(json.dumps(out))
sys.stdout.flush()
