"""Policies from their checkpoints: the kept checkpoints of training runs (:class:`~jaxcook.agents.rundir.RunDir`)
and stacking several that share one network and env spec into one params pytree with a leading member axis."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp

from jaxcook.agents.networks import make_network
from jaxcook.agents.rundir import RunDir, RunDirError
from jaxcook.env import EnvSpec
from jaxcook.io.checkpoints import load_checkpoint, read_metadata


class PolicyLoadError(ValueError):
    """Checkpoints that are missing or cannot be loaded together."""


def params_template(network, spec: EnvSpec, dtype=None):
    """The structure, shapes and dtypes of ``network``'s params for one player's observation in ``spec`` (a
    checkpoint template), from shapes alone: ``jax.eval_shape`` computes nothing (an eager reset and init would
    run op by op, seconds of tiny compiles). ``dtype``: the observation's dtype the network was built for
    (default: the environment's)."""
    o, _ = jax.eval_shape(spec.env().reset, jax.random.PRNGKey(0), spec.params())
    one = jax.ShapeDtypeStruct((1,) + o.shape[1:], dtype or o.dtype)  # one player's observation, batch of 1
    return jax.eval_shape(network.init, jax.random.PRNGKey(0), one)


def checkpoint_paths(run_dirs: Sequence[str | Path], final_only: bool = False) -> list[Path]:
    """The kept checkpoints of ``run_dirs``, each run's in (seed, checkpoint) order (``final_only``: its last)."""
    out = []
    for d in run_dirs:
        try:
            out += RunDir(d).checkpoint_paths(final_only)
        except RunDirError as e:
            raise PolicyLoadError(str(e)) from None
    return out


def load_policies(paths: Sequence[Path]):
    """(names, stacked params, network, metadata of the first) for checkpoints sharing one network and env spec;
    the metadata's ``env`` is the env spec they record (derived for checkpoints written before it was stored:
    :meth:`~jaxcook.env.EnvSpec.from_metadata`), which :func:`env_spec` reads back."""
    metas = [read_metadata(p) for p in paths]
    first = metas[0]
    spec = EnvSpec.from_metadata(first)
    for p, m in zip(paths, metas):
        for key in ("network", "hidden", "obs", "layout"):
            if m.get(key) != first.get(key):
                raise PolicyLoadError(f"{p}: {key}={m.get(key)!r} differs from {paths[0]}: {first.get(key)!r}")
        diff = EnvSpec.from_metadata(m).differences(spec)
        if diff:
            raise PolicyLoadError(f"{p}: env spec differs from {paths[0]}'s ({'; '.join(diff)})")
    network = make_network(first["network"], hidden=tuple(first["hidden"]))
    template = params_template(network, spec)
    trees = [load_checkpoint(p, template=template)[0] for p in paths]
    names = [f"{Path(p).parents[1].name}/{p.stem}" for p in paths]
    return names, jax.tree.map(lambda *x: jnp.stack(x), *trees), network, {**first, "env": spec.to_dict()}


def env_spec(meta: dict) -> EnvSpec:
    """The env spec of a checkpoint's metadata (as :func:`load_policies` returns it, or as read)."""
    return EnvSpec.from_metadata(meta)
