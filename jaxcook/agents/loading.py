"""Policies from their checkpoints: the kept checkpoints of training runs (``<run>/population/seedS_ckptC.ckpt``)
and stacking several that share one network into one params pytree with a leading member axis."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp

from jaxcook.agents.networks import make_network
from jaxcook.env import Overcooked, make_params
from jaxcook.io.checkpoints import load_checkpoint, read_metadata


class PolicyLoadError(ValueError):
    """Checkpoints that are missing or cannot be loaded together."""


def params_template(network, obs: str, layout: str, rules: str = "2019", dtype=None):
    """The structure, shapes and dtypes of ``network``'s params for one player's observation ``obs`` on
    ``layout`` (a checkpoint template), from shapes alone: ``jax.eval_shape`` computes nothing (an eager reset and
    init would run op by op, seconds of tiny compiles). ``dtype``: the observation's dtype the network was
    built for (default: the environment's)."""
    o, _ = jax.eval_shape(Overcooked(obs=obs).reset, jax.random.PRNGKey(0), make_params(layout, rules))
    one = jax.ShapeDtypeStruct((1,) + o.shape[1:], dtype or o.dtype)  # one player's observation, batch of 1
    return jax.eval_shape(network.init, jax.random.PRNGKey(0), one)


def checkpoint_paths(run_dirs: Sequence[str | Path], final_only: bool = False) -> list[Path]:
    out = []
    for d in run_dirs:
        paths = sorted(Path(d, "population").glob("seed*_ckpt*.ckpt"),
                       key=lambda p: tuple(int(v) for v in p.stem.replace("seed", "").split("_ckpt")))
        if not paths:
            raise PolicyLoadError(f"{d}: no checkpoints in population/")
        if final_only:
            last = max(int(p.stem.split("_ckpt")[1]) for p in paths)
            paths = [p for p in paths if int(p.stem.split("_ckpt")[1]) == last]
        out += paths
    return out


def load_policies(paths: Sequence[Path]):
    """(names, stacked params, network, metadata of the first) for checkpoints sharing one network."""
    metas = [read_metadata(p) for p in paths]
    first = metas[0]
    for p, m in zip(paths, metas):
        for key in ("network", "hidden", "obs", "layout"):
            if m.get(key) != first.get(key):
                raise PolicyLoadError(f"{p}: {key}={m.get(key)!r} differs from {paths[0]}: {first.get(key)!r}")
    network = make_network(first["network"], hidden=tuple(first["hidden"]))
    template = params_template(network, first["obs"], first["layout"], first["rules"])
    trees = [load_checkpoint(p, template=template)[0] for p in paths]
    names = [f"{Path(p).parents[1].name}/{p.stem}" for p in paths]
    return names, jax.tree.map(lambda *x: jnp.stack(x), *trees), network, first
