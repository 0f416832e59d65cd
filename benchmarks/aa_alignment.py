"""Cost of the AA agent's online alignment against a plain PPO policy step, in a vmapped rollout.

Both rollouts play N cramped_room games for T steps (jitted lax.scan): a PPO policy (the default MLP on the
featurized96 observation) against a random partner, and the same with the AA agent's alignment
(partner features from the event counters, time scaling, exact simplex weights against K archetypes) computed
every step on top. The difference is the alignment's cost; printed as a ratio of the plain rollout's time.
Both return the final state, so the simulator's event counters are computed in both (a PPO rollout that drops
them lets XLA skip the event log, which would charge its cost to the alignment). Compile time apart; 9 interleaved
repetitions, the median of the per-pair ratios; machine and versions recorded.

    python benchmarks/aa_alignment.py --envs 1024 --k 3
"""

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.networks import make_network
from jaxcook.archetypes.agent import partner_features
from jaxcook.env import EnvSpec, Overcooked
from jaxcook.io.cli import run_script
from jaxcook.solvers.simplex import project, simplex_projector


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", type=int, default=1024)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--k", type=int, default=3)
    p.add_argument("--reps", type=int, default=9)
    a = p.parse_args(argv)
    env = Overcooked(obs="featurized96", obs_dtype=jnp.float32)
    params = EnvSpec("cramped_room", obs=None).params()
    net = make_network("mlp", hidden=(128, 128))
    pparams = net.init(jax.random.PRNGKey(0), jnp.zeros((1, 96)))
    rng = np.random.default_rng(0)
    proj = simplex_projector(rng.uniform(0, 30, (a.k, 4)), dtype=np.float32)
    n = a.envs

    def rollout(with_alignment: bool):
        def body(carry, _):
            state, key, acc = carry
            key, k1, k2, k3 = jax.random.split(key, 4)
            obs = jax.vmap(env.observe, in_axes=(0, None))(state, params)
            act0 = net.apply(pparams, obs[:, 0])[0].sample(seed=k1)
            act1 = jax.random.randint(k2, (n,), 0, 6)
            if with_alignment:
                seat = jnp.zeros((n,), jnp.int32)
                w = project(proj, partner_features(state, seat) * (400.0 / jnp.maximum(state.time, 1)[:, None]))
                acc = acc + w
            state, _ = jax.vmap(env.step_env, in_axes=(0, 0, None))(state, jnp.stack([act0, act1], -1), params)
            return (state, key, acc), None

        def run(key):
            _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, n), params)
            (state, _, acc), _ = jax.lax.scan(body, (state, key, jnp.zeros((n, a.k))), None, length=a.steps)
            return state, acc  # the whole final state: the event counters are live in both rollouts

        return jax.jit(run)

    fns, out = {}, {}
    for name, flag in (("ppo", False), ("ppo+alignment", True)):
        fns[name] = rollout(flag)
        t0 = time.perf_counter()
        jax.block_until_ready(fns[name](jax.random.PRNGKey(1)))
        out[name] = {"compile_s": time.perf_counter() - t0, "times": []}
    # interleaved repetitions (ppo, ppo+alignment, ppo, ...): load on a shared machine hits both alike
    for r in range(a.reps):
        for name, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(jax.random.PRNGKey(2 + r)))
            out[name]["times"].append(time.perf_counter() - t0)
    pair = np.array(out["ppo+alignment"]["times"]) / np.array(out["ppo"]["times"]) - 1.0
    for v in out.values():
        v["median_s"] = float(np.median(v["times"]))
        v["us_per_env_step"] = v["median_s"] / (n * a.steps) * 1e6
    extra = out["ppo+alignment"]["median_s"] - out["ppo"]["median_s"]
    ratio = float(np.median(pair))  # median over the interleaved pairs
    print(f"{n} envs x {a.steps} steps, K = {a.k}")
    for name, v in out.items():
        print(f"  {name:15s} {v['median_s']:.3f} s  ({v['us_per_env_step']:.3f} us/env-step; "
              f"compile {v['compile_s']:.1f} s)")
    print(f"  alignment adds {extra * 1e3:.1f} ms (difference of medians); median over {a.reps} interleaved pairs: "
          f"{100 * ratio:.1f}% of the plain PPO rollout "
          f"(pairs from {100 * pair.min():.1f}% to {100 * pair.max():.1f}%)")
    print(json.dumps({"machine": platform.processor() or platform.machine(), "cpus": jax.device_count(),
                      "jax": jax.__version__, "envs": n, "k": a.k, **{k: v["median_s"] for k, v in out.items()},
                      "alignment_fraction": ratio}))


if __name__ == "__main__":
    run_script(main, compile_cache=False)  # it times compiles
