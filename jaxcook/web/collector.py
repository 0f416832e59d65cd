"""The garbage collector paced by the tick: no full pass while games are live, a freeze instead.

Left to CPython, a full pass over hundreds of connections' objects lands mid-tick (570 ms measured with 500
games). Paced to run between ticks once a minute it still cost 265-294 ms at 1,000 games (the pass after the
games' arrival walks every new connection's objects), two periods of the 6.67 Hz tick: a missed tick. So while
any game is live, the periodic pass is a young pass (generations 0 and 1: what the last ticks made) followed by
``gc.freeze()``, which moves what survived into the permanent generation without walking it (constant time).
The full pass, everything unfrozen and collected, runs when nothing is live (between a study's games, at the
end of a benchmark level), or, as a guard against a server that is never idle, once more than
``max_frozen_growth`` objects were frozen since the last full pass (a long pause, logged). Cyclic garbage
among frozen objects (a finished game's connection) waits for that pass; memory stays bounded by it.
"""

from __future__ import annotations

import gc
import logging
import time

log = logging.getLogger("jaxcook.web")


class CollectorPacer:
    """Takes over CPython's collector for one running server (:meth:`start` ... :meth:`stop`)."""

    def __init__(self, full_gc_s: float | None, max_frozen_growth: int = 2_000_000):
        if max_frozen_growth < 1:
            raise ValueError(f"max_frozen_growth must be >= 1, got {max_frozen_growth}")
        self.full_gc_s = full_gc_s
        self.max_frozen_growth = max_frozen_growth
        self.count, self.seconds, self.max = 0, 0.0, 0.0
        self.passes, self.full_passes = 0, 0
        self._t0 = 0.0
        self._threshold: tuple | None = None
        self._last = 0.0
        self._frozen_after_full = 0

    def start(self) -> None:
        gc.collect()
        gc.freeze()  # what exists now lives as long as the server: the collector need not walk it each tick
        self._frozen_after_full = gc.get_freeze_count()
        gc.callbacks.append(self._timer)
        if self.full_gc_s is not None:
            self._threshold = gc.get_threshold()
            gc.set_threshold(self._threshold[0], self._threshold[1], 1_000_000)  # no automatic full pass
            self._last = time.monotonic()

    def stop(self) -> None:
        if self._timer in gc.callbacks:
            gc.callbacks.remove(self._timer)
        if self._threshold is not None:
            gc.set_threshold(*self._threshold)
            self._threshold = None
        gc.unfreeze()  # hand the process's collector back as it was

    def after_tick(self, idle: bool) -> None:
        """Every ``full_gc_s`` seconds, right after a tick: the full pass if ``idle`` (no game live) or the
        frozen objects grew past ``max_frozen_growth``; otherwise a young pass and a freeze."""
        if self._threshold is None or time.monotonic() - self._last < self.full_gc_s:
            return
        grown = gc.get_freeze_count() - self._frozen_after_full
        if idle or grown > self.max_frozen_growth:
            if not idle:
                log.warning("full garbage collection while games are live: %d objects frozen since the last "
                            "full pass (max_frozen_growth %d)", grown, self.max_frozen_growth)
            gc.unfreeze()
            gc.collect()
            gc.freeze()
            self._frozen_after_full = gc.get_freeze_count()
            self.full_passes += 1
        else:
            gc.collect(1)
            gc.freeze()
        self.passes += 1
        self._last = time.monotonic()

    def _timer(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            dt = time.perf_counter() - self._t0
            self.count += 1
            self.seconds += dt
            self.max = max(self.max, dt)

    def stats(self) -> dict:
        return {"collections": self.count, "seconds": round(self.seconds, 4), "max_ms": round(self.max * 1e3, 2),
                "passes": self.passes, "full_passes": self.full_passes, "frozen": gc.get_freeze_count()}

    def reset(self) -> None:
        self.count, self.seconds, self.max = 0, 0.0, 0.0
        self.passes, self.full_passes = 0, 0
