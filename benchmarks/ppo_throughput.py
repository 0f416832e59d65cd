"""End-to-end PPO training throughput and time to a sparse return of 200 on cramped_room.

    python benchmarks/ppo_throughput.py              # 1 seed, default PPOConfig, stops at return >= 200
    python benchmarks/ppo_throughput.py --seeds 5    # the population, vmapped

Compile time is reported apart; env-steps/s counts every env step of every seed after compilation (one env
step = one joint transition; self-play learns from both seats).

The comparison with JaxMARL's own IPPO script (time to competence, compile included, 3 seeds each) is
``benchmarks/time_to_competence.py``.
"""

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.io.cli import run_script
from jaxcook.rl.ppo import make_train, ppo_config


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--layout", default="cramped_room")
    p.add_argument("--target", type=float, default=200.0, help="training return to reach (all seeds)")
    p.add_argument("--chunk-updates", type=int, default=5)
    p.add_argument("--split", action="store_true",
                   help="only measure where an update's time goes: 1 vs 4 epochs, 5-update chunks, median of 3")
    p.add_argument("--out", default="benchmarks/results/ppo_throughput.json")
    args = p.parse_args(argv)
    if args.split:
        return time_split(args.layout)
    cfg = ppo_config(layout=args.layout)
    init, chunk, _ = make_train(cfg)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(args.seeds)])
    t0 = time.perf_counter()
    ts = jax.jit(jax.vmap(init))(keys)
    step = (jax.jit(jax.vmap(chunk, in_axes=(0, None, None)), static_argnums=1)
            .lower(ts, args.chunk_updates, None).compile())
    compile_s = time.perf_counter() - t0
    train_s, done, reached = 0.0, 0, None
    history = []
    while done < cfg.num_updates:
        t1 = time.perf_counter()
        ts, m, _ = step(ts, None)
        ret = np.asarray(m["episode_return"])[:, -1]
        train_s += time.perf_counter() - t1
        done += args.chunk_updates
        history.append((done * cfg.steps_per_update, float(ret.min()), train_s))
        print(f"update {done:4d} env steps/seed {done * cfg.steps_per_update:>9,d} min return {ret.min():6.1f} "
              f"({train_s:6.1f}s)", flush=True)
        if reached is None and ret.min() >= args.target:
            reached = {"env_steps_per_seed": done * cfg.steps_per_update, "train_s": train_s,
                       "wall_s_with_compile": train_s + compile_s}
            break
    rate = done * cfg.steps_per_update * args.seeds / train_s
    result = {"seeds": args.seeds, "layout": args.layout, "compile_s": compile_s, "env_steps_per_s": rate,
              "reached_target": reached, "target": args.target, "history": history,
              "devices": [str(d) for d in jax.devices()], "jax": jax.__version__}
    print(json.dumps({k: v for k, v in result.items() if k not in ("history",)}, default=str))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))


def time_split(layout: str) -> None:
    """Seconds per update with 1 and with 4 PPO epochs: the difference / 3 is one epoch over the batch, the
    rest the rollout and GAE."""
    per_update = {}
    for epochs in (1, 4):
        init, chunk, _ = make_train(ppo_config(layout=layout, update_epochs=epochs))
        ts = jax.jit(init)(jax.random.PRNGKey(0))
        step = jax.jit(chunk, static_argnums=1).lower(ts, 5, None).compile()
        ts, m, _ = step(ts, None)
        jax.block_until_ready(m)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            ts, m, _ = step(ts, None)
            jax.block_until_ready(m)
            times.append(time.perf_counter() - t0)
        per_update[epochs] = float(np.median(times)) / 5
    epoch = (per_update[4] - per_update[1]) / 3
    print(f"s per update: 1 epoch {per_update[1]:.3f}, 4 epochs {per_update[4]:.3f}; one epoch {epoch:.3f}, rollout + "
          f"GAE {per_update[1] - epoch:.3f}; the 4 epochs are {100 * 4 * epoch / per_update[4]:.0f}% of an update")


if __name__ == "__main__":
    run_script(main, compile_cache=False)  # it times compiles
