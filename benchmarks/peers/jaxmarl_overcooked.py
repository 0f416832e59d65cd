#!/usr/bin/env python
"""Throughput of JaxMARL 0.2.0's Overcooked (``jaxmarl.environments.overcooked.Overcooked``).

Peer benchmark for jaxcook's ``benchmarks/env_steps.py``. Runs in its own venv
(``/work/venv_jaxmarl/bin/python``, see benchmarks/peers/README.md), never in the project venv.

For each (layout, N): ``jax.jit`` of a ``lax.scan`` over T steps of ``jax.vmap(env.step)``
over N environments. Each step draws uniformly random actions (0..5) for both agents with
``jax.random``, splits one key per env, and calls JaxMARL's public ``env.step``, which does its
own auto-reset at ``max_steps=400``. The observations it returns (26 channels, both agents)
and the rewards and dones are reduced into a checksum carried through the scan, so XLA
cannot drop them; the checksum is returned and blocked on.

Env start steps are staggered uniformly over [0, 400) so that auto-resets happen inside the
timed window (JaxMARL's step computes the reset state every step and selects it, so the cost
does not depend on this, but the measured work is then the same as a long run's).

compile_s = trace + lower + XLA compile of the rollout (AOT, ``.lower().compile()``), measured
apart from running; first_run_s = the first execution; steps_per_s = N * T / median over
``--repeats`` timed executions (``block_until_ready`` on the checksum). The env state is carried
(donated) from one execution to the next, so episodes run on.

With ``--json`` one JSON object is printed on stdout; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import sys
import time
import warnings

# 2019 grids (rows), with the start cells: player 0 = '1', player 1 = '2'.
GRIDS_2019 = {
    "cramped_room": ["XXPXX", "O  2O", "X1  X", "XDXSX"],
    "asymmetric_advantages": ["XXXXXXXXX", "O XSXOX S", "X   P 1 X", "X2  P   X", "XXXDXDXXX"],
    "coordination_ring": ["XXXPX", "X 1 P", "D2X X", "O   X", "XOSXX"],
    "forced_coordination": ["XXXPX", "O X1P", "O2X X", "D X X", "XXXSX"],
    "counter_circuit": ["XXXPPXXX", "X  2   X", "D XXXX S", "X  1   X", "XXXOOXXX"],
}
# jaxcook layout names -> JaxMARL's.
LAYOUT_MAP = {
    "cramped_room": "cramped_room",
    "asymmetric_advantages": "asymm_advantages",
    "coordination_ring": "coord_ring",
    "forced_coordination": "forced_coord",
    "counter_circuit": "counter_circuit",
}
MAX_STEPS = 400


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@contextlib.contextmanager
def stdout_to_stderr():
    """Send fd 1 to stderr. jaxmarl prints on import, and its mabrax module resets
    sys.stdout to sys.__stdout__, so contextlib.redirect_stdout is not enough."""
    saved_obj = sys.stdout
    sys.stdout.flush()
    saved_fd = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved_fd, 1)
        os.close(saved_fd)
        sys.stdout = saved_obj


def machine_info() -> dict:
    info = {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
    }
    try:
        info["cpu_affinity"] = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        pass
    try:
        info["loadavg_at_start"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover
        pass
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        pass
    return info


def jaxmarl_grid(layout) -> list[str]:
    """JaxMARL layout dict -> grid rows in the 2019 symbols (agent_0 = '1', agent_1 = '2')."""
    import numpy as np

    h, w = int(layout["height"]), int(layout["width"])
    cells = [[" "] * w for _ in range(h)]

    def put(key, ch):
        for idx in np.asarray(layout[key]).tolist():
            cells[idx // w][idx % w] = ch

    put("wall_idx", "X")
    put("goal_idx", "S")
    put("plate_pile_idx", "D")
    put("onion_pile_idx", "O")
    put("pot_idx", "P")
    for i, idx in enumerate(np.asarray(layout["agent_idx"]).tolist()):
        cells[idx // w][idx % w] = str(i + 1)
    return ["".join(r) for r in cells]


def strip_starts(rows: list[str]) -> list[str]:
    return [r.replace("1", " ").replace("2", " ") for r in rows]


def starts(rows: list[str]) -> dict:
    out = {}
    for y, r in enumerate(rows):
        for x, c in enumerate(r):
            if c in "12":
                out[f"player{int(c) - 1}"] = [x, y]
    return out


def build_rollout(env, n: int, t: int, step_name: str):
    import jax
    import jax.numpy as jnp

    step_fn = getattr(env, step_name)
    vstep = jax.vmap(step_fn)

    def rollout(key, state, cs, resets):
        def body(carry, _):
            key, state, cs, resets = carry
            key, k0, k1, ks = jax.random.split(key, 4)
            actions = {
                "agent_0": jax.random.randint(k0, (n,), 0, 6),
                "agent_1": jax.random.randint(k1, (n,), 0, 6),
            }
            step_keys = jax.random.split(ks, n)
            obs, state, rew, dones, _info = vstep(step_keys, state, actions)
            used = (
                jnp.sum(obs["agent_0"], dtype=jnp.uint32)
                + jnp.sum(obs["agent_1"], dtype=jnp.uint32)
                + jnp.sum(rew["agent_0"]).astype(jnp.uint32)
            )
            resets = resets + jnp.sum(dones["__all__"], dtype=jnp.int32)
            return (key, state, cs + used, resets), None

        (key, state, cs, resets), _ = jax.lax.scan(body, (key, state, cs, resets), None, length=t)
        return key, state, cs, resets

    return jax.jit(rollout, donate_argnums=(1,))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Example: /work/venv_jaxmarl/bin/python benchmarks/peers/jaxmarl_overcooked.py --json",
    )
    p.add_argument("--layouts", default="cramped_room,counter_circuit",
                   help="comma list of jaxcook layout names (default: %(default)s)")
    p.add_argument("--n-envs", default="1,64,1024,4096,16384",
                   help="comma list of batch sizes N (default: %(default)s)")
    p.add_argument("--steps", type=int, default=128,
                   help="scan length T per execution (default: %(default)s)")
    p.add_argument("--max-env-steps", type=int, default=1 << 19,
                   help="cap on N*T per execution: large N get T = max(--min-steps, cap // N) "
                        "(default: %(default)s, so N=16384 runs T=32)")
    p.add_argument("--min-steps", type=int, default=16, help="lower bound on T (default: %(default)s)")
    p.add_argument("--repeats", type=int, default=5, help="timed executions, median reported (default: %(default)s)")
    p.add_argument("--step-fn", default="step", choices=["step", "step_env"],
                   help="'step' (public API, auto-reset, default) or 'step_env' (no auto-reset; "
                        "diagnostic only, shows what the per-step reset costs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = p.parse_args(argv)

    warnings.filterwarnings("ignore", category=DeprecationWarning)
    # jaxmarl prints "Importing submoduled environments..." on stdout at import: keep stdout clean.
    with stdout_to_stderr():
        import jax
        import jax.numpy as jnp
        import jaxmarl
        from jaxmarl.environments.overcooked import Overcooked, overcooked_layouts

    from importlib.metadata import version

    versions = {
        "jax": jax.__version__,
        "jaxlib": version("jaxlib"),
        "jaxmarl": getattr(jaxmarl, "__version__", version("jaxmarl")),
        "flax": version("flax"),
        "numpy": version("numpy"),
    }
    log(f"[jaxmarl] versions {versions}; backend {jax.default_backend()} devices {jax.devices()}")

    layouts = [s.strip() for s in args.layouts.split(",") if s.strip()]
    ns = [int(s) for s in args.n_envs.split(",") if s.strip()]

    layout_info = {}
    for name in layouts:
        jm_name = LAYOUT_MAP.get(name, name)
        grid = jaxmarl_grid(overcooked_layouts[jm_name])
        entry = {"jaxmarl_layout": jm_name, "grid": grid}
        if name in GRIDS_2019:
            ref = GRIDS_2019[name]
            entry["terrain_matches_2019"] = strip_starts(grid) == strip_starts(ref)
            entry["starts_match_2019"] = starts(grid) == starts(ref)
            entry["starts_jaxmarl"] = starts(grid)
            entry["starts_2019"] = starts(ref)
        layout_info[name] = entry
        log(f"[jaxmarl] layout {name} -> {jm_name}: {' / '.join(grid)}  "
            f"terrain==2019: {entry.get('terrain_matches_2019')}, starts==2019: {entry.get('starts_match_2019')}")

    results = []
    key = jax.random.PRNGKey(args.seed)
    for name in layouts:
        jm_name = layout_info[name]["jaxmarl_layout"]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = Overcooked(layout=overcooked_layouts[jm_name], max_steps=MAX_STEPS)
        for n in ns:
            t = args.steps
            if n * t > args.max_env_steps:
                t = max(args.min_steps, args.max_env_steps // n)
            key, k_reset, k_step, k_run = jax.random.split(key, 4)
            _obs, state = jax.jit(jax.vmap(env.reset))(jax.random.split(k_reset, n))
            # stagger episode clocks so auto-resets fall inside the timed window
            state = state.replace(step=jax.random.randint(k_step, (n,), 0, MAX_STEPS).astype(state.step.dtype))
            cs = jnp.zeros((), jnp.uint32)
            resets = jnp.zeros((), jnp.int32)
            jax.block_until_ready(state)

            rollout = build_rollout(env, n, t, args.step_fn)
            t0 = time.perf_counter()
            compiled = rollout.lower(k_run, state, cs, resets).compile()
            compile_s = time.perf_counter() - t0

            t0 = time.perf_counter()
            k_run, state, cs, resets = compiled(k_run, state, cs, resets)
            cs.block_until_ready()
            first_run_s = time.perf_counter() - t0

            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                k_run, state, cs, resets = compiled(k_run, state, cs, resets)
                cs.block_until_ready()
                times.append(time.perf_counter() - t0)
            med = statistics.median(times)
            res = {
                "layout": name,
                "jaxmarl_layout": jm_name,
                "n_envs": n,
                "steps": t,
                "repeats": args.repeats,
                "step_fn": args.step_fn,
                "compile_s": compile_s,
                "first_run_s": first_run_s,
                "run_s_median": med,
                "steps_per_s": n * t / med,
                "steps_per_s_min": n * t / max(times),
                "steps_per_s_max": n * t / min(times),
                "checksum": int(cs),
                "episodes_reset": int(resets),
            }
            results.append(res)
            log(f"[jaxmarl] {name:16s} N={n:6d} T={t:4d}: compile {compile_s:6.2f}s, first run "
                f"{first_run_s:7.3f}s, {res['steps_per_s']:12.0f} steps/s (median of {args.repeats})")
            del compiled, state

    out = {
        "peer": "jaxmarl",
        "engine": "jaxmarl.environments.overcooked.Overcooked (v1), max_steps=400, random_reset=False",
        "step": f"jit(scan(vmap(env.{args.step_fn}))), random actions, obs/rewards/dones reduced into a checksum",
        "versions": versions,
        "backend": jax.default_backend(),
        "machine": machine_info(),
        "layouts": layout_info,
        "results": results,
    }
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
