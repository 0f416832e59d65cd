"""The chunk driver: ``driver(ts, k, partner_params) -> (ts, metrics [seeds, k], checkpoints)`` for ``k`` updates
of every seed, on one device or several: a :class:`SplitChunk` (the rollout and the PPO epochs as two programs,
called update by update: they compile in parallel and reach the first update sooner), its state kept where the run
placed it (one device's mesh, or sharded by seed or env over several: GSPMD compiles each program once for the
mesh). It keeps a chunk's checkpoints with :func:`jaxcook.rl.ppo.checkpoint_slots`, the selection the fused
``Trainer.train_chunk`` (the pure API, one ``lax.scan``) makes in-graph."""

from __future__ import annotations

import threading

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.rl.ppo import PPOConfig, checkpoint_slots, program_options


def _first_update(update: jax.Array) -> int:
    """The update count of a seed-stacked state (every seed's is the same), read from this process's own shard (a
    state sharded over processes is not fetched whole)."""
    if isinstance(update, jax.Array) and not update.is_fully_addressable:
        update = update.addressable_shards[0].data
    return int(np.asarray(update).reshape(-1)[0])


def _stack(trees: list):
    """Same-shaped trees stacked on a new axis 1 (``[seeds, ...]`` -> ``[seeds, len(trees), ...]``): on the host
    when every leaf is this process's, else on the devices (a state spread over processes: the run gathers it)."""
    if all(not isinstance(x, jax.Array) or x.is_fully_addressable for x in jax.tree.leaves(trees)):
        return jax.tree.map(lambda *x: np.stack(x, axis=1), *jax.device_get(trees))
    return jax.tree.map(lambda *x: jnp.stack(x, axis=1), *trees)


class SplitChunk:
    """A chunk of updates as two programs, the rollout (``Trainer.collect``) and the PPO epochs (``Trainer.learn``),
    each vmapped over seeds and jitted, called in turn update by update: the same updates as the fused chunk
    program (``train_chunk`` under one ``jax.lax.scan``), with its return values (metrics ``[seeds, k]``, the
    chunk's checkpoints), as two smaller programs that compile in parallel (:meth:`compile_jobs`: two lanes of
    :func:`compile_ahead`). On two CPU cores that reaches the first update 1-2 s sooner than compiling the fused
    program; the updates themselves cost the same (docs/trainer.md).

    ``placed``: where the state lives, so each program compiles once: one sharding (one device's replicated mesh:
    every output committed to it, as the state went in), a tree of shardings shaped like the state (several
    devices, as :func:`~jaxcook.rl.sharding.shard_train_state` placed it: the state comes out placed so, the
    batch and metrics as GSPMD leaves them), or None (nothing constrained)."""

    def __init__(self, trainer, config: PPOConfig, placed):
        if placed is None:
            fix = lambda out: out
        elif isinstance(placed, jax.sharding.Sharding):
            fix = lambda out: jax.lax.with_sharding_constraint(out, placed)
        else:  # the state's own shardings: only the state is pinned
            fix = lambda out: (jax.lax.with_sharding_constraint(out[0], placed), out[1])
        opts = program_options("chunk")

        def collect(ts, partner_params):
            return fix(jax.vmap(trainer.collect, in_axes=(0, None))(ts, partner_params))

        def learn(ts, batch):
            return fix(jax.vmap(trainer.learn)(ts, batch))

        self.collect = jax.jit(collect, compiler_options=opts)
        self.learn = jax.jit(learn, compiler_options=opts)
        self.checkpoint_updates = config.checkpoint_updates
        self.placed = placed

    def compile_jobs(self, state_shapes, partner_params=None) -> tuple[list, list]:
        """Two lanes for :func:`compile_ahead`: the rollout at the shapes of the (seed-stacked) state and of the
        partners' params, placed as the run places them, and the epochs at the shapes the rollout returns (read
        from the rollout's trace, which the jit cache shares, once the first lane has traced it: the caller's
        thread traces neither). Nothing for a state over several devices (placed after init): it compiles at the
        first call."""
        if self.placed is not None and not isinstance(self.placed, jax.sharding.Sharding):
            return [], []
        placed = lambda x: jax.ShapeDtypeStruct(np.shape(x), x.dtype, sharding=self.placed)
        state_shapes = jax.tree.map(placed, state_shapes)
        partner_shapes = None if partner_params is None else jax.tree.map(placed, partner_params)
        traced = threading.Event()

        def rollout():
            try:
                lowered = self.collect.trace(state_shapes, partner_shapes).lower()
            finally:
                traced.set()
            lowered.compile()

        def epochs():
            traced.wait()
            out = jax.tree.map(placed, jax.eval_shape(self.collect, state_shapes, partner_shapes))
            self.learn.lower(*out).compile()

        return [rollout], [epochs]

    def __call__(self, ts, num_updates: int, partner_params=None):
        start = _first_update(ts.update)
        index, inside = checkpoint_slots(start, num_updates, np.asarray(self.checkpoint_updates, np.int32))
        wanted = {int(index[c]): c for c in np.flatnonzero(inside)}  # update in the chunk -> checkpoint slot
        metrics, kept = [], {}
        for i in range(num_updates):
            ts, (m, params) = self.learn(*self.collect(ts, partner_params))
            metrics.append(m)
            if i in wanted:
                kept[wanted[i]] = params
        metrics = _stack(metrics)
        seeds = int(np.shape(ts.update)[0])
        c = len(self.checkpoint_updates)
        filler = kept[min(kept)] if kept else params  # where a checkpoint falls outside the chunk (masked out)
        ckpts = {"params": _stack([kept.get(j, filler) for j in range(c)]),
                 "mask": np.broadcast_to(np.isin(np.arange(c), list(kept)), (seeds, c)),
                 "update": np.broadcast_to(np.asarray(self.checkpoint_updates, np.int32), (seeds, c))}
        return ts, metrics, ckpts
