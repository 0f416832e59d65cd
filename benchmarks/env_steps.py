"""Environment throughput: jaxcook vs JaxMARL 0.2.0's Overcooked vs the reference engine, in one run.

One env-step = one joint transition of both players. Every engine gets the same work per step: uniformly random
joint actions (one ``jax.random.bits`` draw mod 6 per step, the same sampler for all), auto-reset at the
400-step horizon (episode clocks staggered so resets happen inside the timed window), and the 26-channel
lossless observation of both players computed every step and kept the way a PPO runner keeps it: in the scan
carry (PureJaxRL's ``last_obs``), returned at the end. jaxcook is measured twice:
``jit(scan(vmap(Overcooked.step)))`` with per-env keys split every step, as JaxMARL runs, and its batch-minor
engine ``BatchedOvercooked`` (env axis last, one key per step; every output equal to the vmapped one,
``tests/test_batched.py``). Compile time is measured apart from run time (median of repeats,
``block_until_ready`` on the checksum). The reference engine runs single-process (its ``mdp`` API).

    python benchmarks/env_steps.py                  # full table (a few minutes on 2 cores)
    python benchmarks/env_steps.py --quick          # N in {1, 1024, 4096}, fewer repeats
    python benchmarks/env_steps.py --breakdown --n-envs 4096   # where a batch-minor step's time goes

JaxMARL is optional (``pip install 'jaxcook[bench]'``); the reference engine comes with the test extra.
Results (with machine and versions) are also written as JSON (``--out``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
import warnings
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from jaxcook.env import BatchedOvercooked, EnvSpec, Overcooked

HORIZON = 400
JAXMARL_NAMES = {"cramped_room": "cramped_room", "counter_circuit": "counter_circuit"}
REFERENCE_NAMES = {"cramped_room": "cramped_room", "counter_circuit": "counter_circuit_o_1order"}


def machine() -> dict:
    info = {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count()}
    with contextlib.suppress(OSError):
        info["loadavg"] = [round(x, 2) for x in os.getloadavg()]
    with contextlib.suppress(OSError):
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                info["cpu_model"] = line.split(":", 1)[1].strip()
                break
    for pkg in ("jax", "jaxlib", "flax", "numpy", "jaxmarl", "overcooked"):
        with contextlib.suppress(PackageNotFoundError):
            info[pkg] = version(pkg)
    info["devices"] = [str(d) for d in jax.devices()]
    return info


def _time(fn, args, repeats):
    """Compile (lower+compile) time, then the median run time over ``repeats`` calls."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(*args)
    jax.block_until_ready(out)  # warm-up run
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = compiled(*args)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return compile_s, float(np.median(times)), out


def random_actions(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Uniform actions 0..5: one draw of random bits mod 6, the same sampler for every engine (``randint``
    costs two draws, and at 4,096 envs its threefry loops alone took about a third of a jaxcook step)."""
    return (jax.random.bits(key, shape, jnp.uint32) % 6).astype(jnp.int32)


def bench_jaxcook(layout: str, n: int, t: int, repeats: int, obs: str):
    env = Overcooked(obs=obs)
    params = EnvSpec(layout, obs=None).params()
    key = jax.random.PRNGKey(0)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(key, n), params)
    state = state.replace(time=jax.random.randint(key, (n,), 0, HORIZON, dtype=jnp.int32))
    vstep = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    obs0 = jnp.zeros((n,) + env.observe(jax.tree.map(lambda x: x[0], state), params).shape, env.obs_dtype)

    def rollout(key, state, obs, params):
        def body(carry, _):
            key, state, obs, cs = carry
            key, ka, ks = jax.random.split(key, 3)
            actions = random_actions(ka, (n, 2))
            obs, state, reward, done, _ = vstep(jax.random.split(ks, n), state, actions, params)
            return (key, state, obs, cs + jnp.sum(reward).astype(jnp.int32)), None

        (key, state, obs, cs), _ = jax.lax.scan(body, (key, state, obs, jnp.int32(0)), None, length=t)
        return cs, obs, state  # the final state too: its event counters must be computed every step

    compile_s, run_s, _ = _time(rollout, (key, state, obs0, params), repeats)
    return {"compile_s": compile_s, "steps_per_s": n * t / run_s}


def bench_batched(layout: str, n: int, t: int, repeats: int):
    """jaxcook's batch-minor engine (``BatchedOvercooked``): the same steps, env axis last, one key per step."""
    env = BatchedOvercooked(obs="lossless26")
    params = EnvSpec(layout, obs=None).params()
    key = jax.random.PRNGKey(0)
    obs0, state = jax.jit(env.reset)(jax.random.split(key, n), params)
    state = state.replace(time=jax.random.randint(key, (n,), 0, HORIZON, dtype=jnp.int32))

    def rollout(key, state, obs, params):
        def body(carry, _):
            key, state, obs, cs = carry
            key, ka, ks = jax.random.split(key, 3)
            actions = random_actions(ka, (2, n))
            obs, state, reward, done, _ = env.step(ks, state, actions, params)
            return (key, state, obs, cs + jnp.sum(reward).astype(jnp.int32)), None

        (key, state, obs, cs), _ = jax.lax.scan(body, (key, state, obs, jnp.int32(0)), None, length=t)
        return cs, obs, state

    compile_s, run_s, _ = _time(rollout, (key, state, obs0, params), repeats)
    return {"compile_s": compile_s, "steps_per_s": n * t / run_s}


def breakdown_batched(layout: str, n: int, t: int, repeats: int) -> dict:
    """Where a batch-minor step's time goes, by ablation in one run: the action draw alone, + the transition
    with auto-reset (as ``step`` runs it), + the observation (= the full step). us per step of the batch."""
    env = BatchedOvercooked(obs="lossless26")
    params = EnvSpec(layout, obs=None).params()
    key = jax.random.PRNGKey(0)
    obs0, state = jax.jit(env.reset)(jax.random.split(key, n), params)
    state = state.replace(time=jax.random.randint(key, (n,), 0, HORIZON, dtype=jnp.int32))

    def make(stage):
        def rollout(key, state, obs, params):
            def body(carry, _):
                key, state, obs, cs = carry
                key, ka, ks = jax.random.split(key, 3)
                actions = random_actions(ka, (2, n))
                if stage == "actions":
                    state = state.replace(time=state.time + actions[0])
                elif stage == "full":
                    obs, state, _, _, _ = env.step(ks, state, actions, params)
                else:  # the transition with auto-reset, without observing
                    state = env.step_state(ks, state, actions, params)[0]
                return (key, state, obs, cs + state.time[0]), None

            (key, state, obs, cs), _ = jax.lax.scan(body, (key, state, obs, jnp.int32(0)), None, length=t)
            return cs, obs, state
        return rollout

    us = {stage: _time(make(stage), (key, state, obs0, params), repeats)[1] / t * 1e6
          for stage in ("actions", "transition", "full")}
    return {"actions_us": us["actions"], "transition_us": us["transition"] - us["actions"],
            "observation_us": us["full"] - us["transition"], "step_us": us["full"]}


def jaxmarl_available() -> bool:
    try:
        with contextlib.redirect_stdout(sys.stderr), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import jaxmarl  # noqa: F401
    except ImportError:
        return False
    return True


def bench_jaxmarl(layout: str, n: int, t: int, repeats: int):
    with contextlib.redirect_stdout(sys.stderr), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from jaxmarl.environments.overcooked import Overcooked as JMOvercooked
        from jaxmarl.environments.overcooked import overcooked_layouts

        env = JMOvercooked(layout=overcooked_layouts[JAXMARL_NAMES[layout]], max_steps=HORIZON)
    key = jax.random.PRNGKey(0)
    _, state = jax.jit(jax.vmap(env.reset))(jax.random.split(key, n))
    state = state.replace(step=jax.random.randint(key, (n,), 0, HORIZON).astype(state.step.dtype))
    vstep = jax.vmap(env.step)

    obs0, _ = jax.jit(jax.vmap(env.reset))(jax.random.split(key, n))

    def rollout(key, state, obs):
        def body(carry, _):
            key, state, obs, cs = carry
            key, ka, ks = jax.random.split(key, 3)
            a = random_actions(ka, (2, n))
            actions = {"agent_0": a[0], "agent_1": a[1]}
            obs, state, reward, _, _ = vstep(jax.random.split(ks, n), state, actions)
            cs = cs + jnp.sum(reward["agent_0"]).astype(jnp.int32)
            return (key, state, obs, cs), None

        (key, state, obs, cs), _ = jax.lax.scan(body, (key, state, obs, jnp.int32(0)), None, length=t)
        return cs, obs

    compile_s, run_s, _ = _time(rollout, (key, state, obs0), repeats)
    return {"compile_s": compile_s, "steps_per_s": n * t / run_s}


def bench_reference(layout: str, steps: int, repeats: int):
    from peers.reference_engine import Runner

    runner = Runner(REFERENCE_NAMES[layout], "mdp", with_obs=True, seed=0)
    runner.run(200)  # warm-up
    times = [runner.run(steps) for _ in range(repeats)]
    return {"steps_per_s": steps / float(np.median(times))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layouts", default="cramped_room,counter_circuit")
    p.add_argument("--n-envs", default="1,64,1024,4096,16384")
    p.add_argument("--steps", type=int, default=128, help="scan length T per timed call (capped by --max-env-steps)")
    p.add_argument("--max-env-steps", type=int, default=1 << 18, help="cap on N*T per call")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--obs", default="lossless26", help="jaxcook observation (the peers always use lossless 26)")
    p.add_argument("--reference-steps", type=int, default=3000)
    p.add_argument("--no-jaxmarl", action="store_true")
    p.add_argument("--no-reference", action="store_true")
    p.add_argument("--quick", action="store_true", help="N in {1, 1024, 4096}, 3 repeats")
    p.add_argument("--breakdown", action="store_true",
                   help="only the batch-minor engine's time split (actions / transition with reset / observation)")
    p.add_argument("--out", default="benchmarks/results/env_steps.json")
    args = p.parse_args(argv)
    if args.quick:
        args.n_envs, args.repeats, args.reference_steps = "1,1024,4096", 3, 1500
    layouts = args.layouts.split(",")
    ns = [int(v) for v in args.n_envs.split(",")]
    use_jaxmarl = not args.no_jaxmarl and jaxmarl_available()
    use_reference = not args.no_reference
    info = machine()
    print(f"# machine: {info.get('cpu_model', '?')}, {info['cpu_count']} cores, jax {info.get('jax')}, "
          f"jaxmarl {info.get('jaxmarl', 'not installed')}, overcooked {info.get('overcooked', 'not installed')}",
          flush=True)
    if args.breakdown:
        for layout in layouts:
            for n in ns:
                t = max(16, min(args.steps, args.max_env_steps // n))
                b = breakdown_batched(layout, n, t, args.repeats)
                print(f"{layout:16s} N={n:6d}  step {b['step_us']:7.0f} us = actions {b['actions_us']:5.0f} + "
                      f"transition with reset {b['transition_us']:5.0f} + observation {b['observation_us']:5.0f}"
                      f"  ({n / b['step_us'] :.2f}M env-steps/s)", flush=True)
        return 0
    rows = []
    for layout in layouts:
        ref = bench_reference(layout, args.reference_steps, args.repeats) if use_reference else None
        for n in ns:
            t = max(16, min(args.steps, args.max_env_steps // n))
            ours = bench_jaxcook(layout, n, t, args.repeats, args.obs)
            fast = bench_batched(layout, n, t, args.repeats) if args.obs == "lossless26" else None
            peer = bench_jaxmarl(layout, n, t, args.repeats) if use_jaxmarl else None
            row = {"layout": layout, "n_envs": n, "steps": t, "jaxcook": ours, "jaxcook_batched": fast,
                   "jaxmarl": peer, "reference": ref}
            rows.append(row)
            line = (f"{layout:16s} N={n:6d}  jaxcook vmap {ours['steps_per_s']:11,.0f}/s "
                    f"(compile {ours['compile_s']:.1f}s)")
            if fast:
                line += f"  batched {fast['steps_per_s']:11,.0f}/s (compile {fast['compile_s']:.1f}s)"
            if peer:
                line += f"  jaxmarl {peer['steps_per_s']:11,.0f}/s  x{ours['steps_per_s'] / peer['steps_per_s']:.1f}"
                if fast:
                    line += f" / x{fast['steps_per_s'] / peer['steps_per_s']:.1f}"
            if ref:
                best = max(ours["steps_per_s"], fast["steps_per_s"] if fast else 0.0)
                line += f"  reference {ref['steps_per_s']:8,.0f}/s  x{best / ref['steps_per_s']:.0f}"
            print(line, flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": info, "args": vars(args), "rows": rows}, indent=1))
    print(f"# written {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
