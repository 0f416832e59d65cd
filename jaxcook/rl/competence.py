"""When a training run became competent: the first update whose training return reaches a target and holds.

Used by ``benchmarks/time_to_competence.py`` for jaxcook and for peers alike, on any logged curve (one return
per update, with its env steps and wall time).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np


@dataclasses.dataclass(frozen=True)
class Competence:
    update: int  # index of the first update at which the run is competent
    env_steps: int
    wall_s: float
    hold_mean: float  # the mean return over the updates after it


def first_competent(env_steps: Sequence[int], returns: Sequence[float], wall_s: Sequence[float],
                    target: float = 200.0, hold: int = 10, floor: float = 180.0) -> Competence | None:
    """The first update whose return is ``>= target`` while the mean over the next ``hold`` updates is
    ``> floor`` (a run that ends before ``hold`` more updates counts only those it has, at least one); ``None``
    if the run never gets there."""
    r = np.asarray(returns, np.float64)
    if not (len(r) == len(env_steps) == len(wall_s)):
        raise ValueError(f"curves of unequal length: {len(env_steps)} steps, {len(r)} returns, {len(wall_s)} times")
    if hold < 0:
        raise ValueError(f"hold must be >= 0, got {hold}")
    for i in np.nonzero(r >= target)[0]:
        after = r[i + 1:i + 1 + hold]
        if hold == 0 or (len(after) and after.mean() > floor):
            return Competence(int(i), int(env_steps[i]), float(wall_s[i]), float(after.mean()) if len(after) else
                              float(r[i]))
    return None
