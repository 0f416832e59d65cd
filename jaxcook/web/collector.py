"""The garbage collector paced by the tick: full passes only between ticks, every ``full_gc_s`` seconds, each
followed by a freeze (left to CPython, a full pass over hundreds of connections' objects landed mid-tick: 570 ms
measured with 500 games), and the collector's pauses timed for the stats.
"""

from __future__ import annotations

import gc
import time


class CollectorPacer:
    """Takes over CPython's collector for one running server (:meth:`start` ... :meth:`stop`)."""

    def __init__(self, full_gc_s: float | None):
        self.full_gc_s = full_gc_s
        self.count, self.seconds, self.max = 0, 0.0, 0.0
        self._t0 = 0.0
        self._threshold: tuple | None = None
        self._last_full = 0.0

    def start(self) -> None:
        gc.collect()
        gc.freeze()  # what exists now lives as long as the server: the collector need not walk it each tick
        gc.callbacks.append(self._timer)
        if self.full_gc_s is not None:
            self._threshold = gc.get_threshold()
            gc.set_threshold(self._threshold[0], self._threshold[1], 1_000_000)  # no automatic full pass
            self._last_full = time.monotonic()

    def stop(self) -> None:
        if self._timer in gc.callbacks:
            gc.callbacks.remove(self._timer)
        if self._threshold is not None:
            gc.set_threshold(*self._threshold)
            self._threshold = None
        gc.unfreeze()  # hand the process's collector back as it was

    def after_tick(self, idle: bool) -> None:
        """The full pass, right after a tick, every ``full_gc_s`` seconds, then a freeze: the next pass walks
        only what was born since, so its pause scales with the churn, not with the number of open
        connections. ``idle`` (no game live): everything is unfrozen and collected (cyclic garbage among frozen
        objects waits for such an idle moment)."""
        if self._threshold is None or time.monotonic() - self._last_full < self.full_gc_s:
            return
        if idle:
            gc.unfreeze()
        gc.collect()
        gc.freeze()
        self._last_full = time.monotonic()

    def _timer(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            dt = time.perf_counter() - self._t0
            self.count += 1
            self.seconds += dt
            self.max = max(self.max, dt)

    def stats(self) -> dict:
        return {"collections": self.count, "seconds": round(self.seconds, 4), "max_ms": round(self.max * 1e3, 2)}

    def reset(self) -> None:
        self.count, self.seconds, self.max = 0, 0.0, 0.0
