"""Compile-ahead: a run's programs compiled in background threads while init compiles and runs (XLA compiles without
the GIL), so the first update starts sooner; the jitted functions' caches serve the real calls."""

from __future__ import annotations

import threading
from collections.abc import Sequence


class _Lanes:
    """The background compile threads of :func:`compile_ahead`."""

    def __init__(self, threads: list[threading.Thread]):
        self.threads = threads

    def join(self) -> None:
        for t in self.threads:
            t.join()


def compile_ahead(*lanes: Sequence[tuple]) -> _Lanes:
    """Compile ``(jitted, *args)`` programs in background threads, one thread per lane, each lane's programs one
    after another (``args``: arrays or ``jax.ShapeDtypeStruct``s with the shardings the real call will pass;
    static args as values; a job may also be a callable that compiles what it finds itself). XLA compiles
    without holding the GIL, so the lanes and the caller's own compiles and runs go on together, and the jitted
    function's cache serves the later call with the same signature. A job that fails is left to fail, with its
    error, in that call. Join before the process may end."""

    def run(jobs):
        for job in jobs:
            try:
                if callable(job):  # a job that finds its own arguments
                    job()
                else:
                    fn, *args = job
                    fn.lower(*args).compile()
            except Exception:  # noqa: BLE001 - the real call reports it
                pass

    threads = [threading.Thread(target=run, args=(list(jobs),), name=f"jaxcook-compile-ahead-{i}", daemon=True)
               for i, jobs in enumerate(lanes) if jobs]
    for t in threads:
        t.start()
    return _Lanes(threads)


def compile_run_ahead(chunk_v, state_shapes, partner_params=None, after: Sequence[tuple] = ()) -> _Lanes:
    """What :func:`~jaxcook.rl.runs.train_population` compiles while init compiles and runs: a
    :class:`~jaxcook.rl.chunks.SplitChunk`'s two programs in two lanes, at the shapes of the (seed-stacked) state
    and placed as the run places it, and ``after`` (e.g.
    the checkpoint evaluation, first needed a quarter into the run) behind the rollout, the longest compile, so
    that it does not hold up the first update. ``chunk_v`` None (a run over several devices, whose driver is made
    once the state is placed): only ``after``; the chunk compiles at its first call."""
    rollout, epochs = chunk_v.compile_jobs(state_shapes, partner_params) if chunk_v is not None else ([], [])
    return compile_ahead([*rollout, *after], epochs)
