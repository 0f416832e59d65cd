"""Spreading training across devices with ``jax.sharding`` (GPUs, TPU cores, CPU host devices, and the devices of
every process of a ``jax.distributed`` run: :mod:`jaxcook.rl.distributed`).

Seeds are independent, so the seed axis (the leading axis of a vmapped TrainState) is split across devices
when the number of seeds is a multiple of the device count; otherwise the env axis of each seed's games is
split (when ``num_envs`` is a multiple) and params are replicated. ``jit`` then compiles one SPMD program
(GSPMD) for the whole mesh: the same code as on one device, and the same numbers.

The state to place is a host (or local) tree, the same on every process; each process puts only its own
devices' shards (:func:`jaxcook.rl.distributed.global_array`).
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxcook.rl.distributed import global_array


def device_mesh(devices=None) -> Mesh:
    devices = jax.devices() if devices is None else devices
    return Mesh(np.asarray(devices), ("d",))


def _put(tree, sharding):
    return jax.tree.map(lambda x: global_array(x, sharding), tree)


def replicated_sharding(devices=None) -> NamedSharding:
    """Every leaf whole on every device (of one device: where :func:`shard_train_state` puts a state then)."""
    return NamedSharding(device_mesh(devices), P())


def shard_train_state(ts, num_seeds: int, num_envs: int, devices=None):
    """Place a seed-stacked TrainState on all devices; returns (state, how) with how in {"none", "seeds", "envs",
    "replicated"}."""
    mesh = device_mesh(devices)
    n = mesh.devices.size
    replicated = replicated_sharding(devices)
    if n == 1:  # committed like the chunk's outputs, so the second chunk does not compile again
        return _put(ts, replicated), "none"
    if num_seeds % n == 0:
        return _put(ts, NamedSharding(mesh, P("d"))), "seeds"
    if num_envs % n == 0:
        by_env = NamedSharding(mesh, P(None, "d"))
        env_fields = {"env_state", "obs", "seat", "partner_carry", "self_partner", "last_return"}
        placed = {field: _put(getattr(ts, field), by_env if field in env_fields else replicated)
                  for field in ts.__dataclass_fields__}
        return ts.replace(**placed), "envs"
    return _put(ts, replicated), "replicated"


def replicate(tree, devices=None):
    if tree is None:
        return None
    return _put(tree, NamedSharding(device_mesh(devices), P()))
