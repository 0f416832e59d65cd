"""The chunk drivers: ``driver(ts, k, partner_params) -> (ts, metrics [seeds, k], checkpoints)`` for ``k`` updates
of every seed. On one device a :class:`SplitChunk` (the rollout and the PPO epochs as two programs, called update by
update: they compile in parallel and reach the first update sooner); over several devices the fused chunk program
(:func:`seed_chunk`: ``Trainer.train_chunk`` under one ``lax.scan``, placed as the run places the state). Both keep a
chunk's checkpoints with :func:`jaxcook.rl.ppo.checkpoint_slots`, in-graph or on the host: one selection.
:func:`chunk_driver` picks one."""

from __future__ import annotations

import threading

import jax
import numpy as np

from jaxcook.rl.ppo import PPOConfig, checkpoint_slots, program_options


class SplitChunk:
    """A chunk of updates as two programs, the rollout (``Trainer.collect``) and the PPO epochs (``Trainer.learn``),
    each vmapped over seeds and jitted, called in turn update by update: the same updates as the fused chunk
    program (``train_chunk`` under one ``jax.lax.scan``), with its return values (metrics ``[seeds, k]``, the
    chunk's checkpoints), as two smaller programs that compile in parallel (:meth:`compile_jobs`: two lanes of
    :func:`compile_ahead`). On two CPU cores that reaches the first update 1-2 s sooner than compiling the fused
    program; the updates themselves cost the same (docs/trainer.md). Every output is committed with ``placed``
    (the one device's replicated sharding), as the state went in, so each program compiles once."""

    def __init__(self, trainer, config: PPOConfig, placed):
        fix = lambda tree: jax.lax.with_sharding_constraint(tree, placed)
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
        thread traces neither)."""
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
        start = int(np.asarray(ts.update).reshape(-1)[0])
        index, inside = checkpoint_slots(start, num_updates, np.asarray(self.checkpoint_updates, np.int32))
        wanted = {int(index[c]): c for c in np.flatnonzero(inside)}  # update in the chunk -> checkpoint slot
        metrics, kept = [], {}
        for i in range(num_updates):
            ts, (m, params) = self.learn(*self.collect(ts, partner_params))
            metrics.append(m)
            if i in wanted:
                kept[wanted[i]] = params
        metrics = jax.tree.map(lambda *x: np.stack(x, axis=1), *jax.device_get(metrics))
        seeds = int(np.shape(ts.update)[0])
        c = len(self.checkpoint_updates)
        filler = kept[min(kept)] if kept else params  # where a checkpoint falls outside the chunk (masked out)
        ckpts = {"params": jax.tree.map(lambda *x: np.stack(x, axis=1),
                                        *jax.device_get([kept.get(j, filler) for j in range(c)])),
                 "mask": np.broadcast_to(np.isin(np.arange(c), list(kept)), (seeds, c)),
                 "update": np.broadcast_to(np.asarray(self.checkpoint_updates, np.int32), (seeds, c))}
        return ts, metrics, ckpts


def seed_chunk(chunk, placed):
    """The chunk vmapped over seeds, jitted (the update count static); the state comes out with the shardings
    ``placed`` (a sharding or a tree of them) as it went in, so every chunk of a run uses one compiled program,
    or as XLA leaves it (None)."""

    def chunk_all(ts, k, partner_params):
        ts, m, ck = jax.vmap(chunk, in_axes=(0, None, None))(ts, k, partner_params)
        return (ts if placed is None else jax.lax.with_sharding_constraint(ts, placed)), m, ck

    return jax.jit(chunk_all, static_argnums=1, compiler_options=program_options("chunk"))



def chunk_driver(trainer, config: PPOConfig, one_device: bool, placed=None):
    """The run's chunk driver: a :class:`SplitChunk` committed to ``placed`` on one device, else the fused program
    (``placed``: the state's shardings, or None to leave them to XLA)."""
    if one_device:
        return SplitChunk(trainer, config, placed)
    return seed_chunk(trainer.train_chunk, placed)
