"""Command-line plumbing shared by the training scripts (the scripts themselves stay thin)."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from jaxcook.rl.ppo import PPOConfig, ppo_config


def add_ppo_args(p: argparse.ArgumentParser) -> None:
    """One ``--flag`` per PPOConfig field, defaults from PPOConfig, plus ``--chunk-updates``."""
    for f in dataclasses.fields(PPOConfig):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if isinstance(default, bool):
            p.add_argument(flag, type=lambda v: v.lower() in ("1", "true", "yes"), default=default,
                           help=f"(default: {default})")
        elif isinstance(default, tuple):
            p.add_argument(flag, type=lambda v, t=type(default[0]): tuple(t(x) for x in v.split(",")),
                           default=default, help=f"comma-separated (default: {','.join(map(str, default))})")
        else:
            p.add_argument(flag, type=type(default), default=default, help=f"(default: {default})")
    p.add_argument("--chunk-updates", type=int, default=10,
                   help="updates per jitted chunk; the run is saved after each (default: %(default)s)")


def config_from_args(args: argparse.Namespace, **overrides) -> PPOConfig:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(PPOConfig)}
    values.update(overrides)
    return ppo_config(**values)


def print_summary(result, run_dir) -> None:
    final = result.metrics["episode_return"][:, -1]
    print(f"done: {run_dir}; final training return per seed: {np.round(final, 1).tolist()} "
          f"(mean {final.mean():.1f}); checkpoints: {len(result.checkpoint_paths)} in {run_dir}/population; "
          f"curve: {run_dir}/learning_curve.png")
