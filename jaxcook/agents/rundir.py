"""A run directory on disk: the one owner of its file names, ``run.json``, and the names of its kept checkpoints.

    <run>/run.json               the run's identity: config, seeds, kind, env spec (and partners, warm start)
    <run>/train_state.ckpt       every seed's full training state, rewritten after each chunk
    <run>/metrics.ckpt           the metrics so far, [seeds, updates] arrays
    <run>/population/seed{S}_ckpt{K}.ckpt   the kept checkpoints (params + metadata, env spec included)
    <run>/learning_curve.png

Training (:mod:`jaxcook.rl.runs`) writes it; evaluation, the studies, the server and the zoo read it through
:class:`RunDir`, so the ``seed*_ckpt*`` naming is written and parsed here alone.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Iterable
from pathlib import Path

from jaxcook.env.spec import EnvSpec
from jaxcook.io.checkpoints import read_metadata

_NAME = re.compile(r"seed(-?\d+)_ckpt(\d+)")


class RunDirError(ValueError):
    """A run directory that is missing, empty, or not a run."""


def checkpoint_name(seed: int, k: int) -> str:
    """The file name of seed ``seed``'s ``k``-th kept checkpoint (``seed3_ckpt1.ckpt``)."""
    return f"seed{int(seed)}_ckpt{int(k)}.ckpt"


def parse_checkpoint_name(path: str | Path) -> tuple[int, int] | None:
    """``(seed, k)`` of a kept checkpoint's file (name or path), None for any other file."""
    m = _NAME.fullmatch(Path(path).name.removesuffix(".ckpt"))
    return None if m is None else (int(m.group(1)), int(m.group(2)))


@dataclasses.dataclass(frozen=True)
class RunDir:
    """One run directory (it need not exist yet: training creates it)."""

    path: Path

    def __init__(self, path: str | Path):
        object.__setattr__(self, "path", Path(path))

    # -- the files ----------------------------------------------------------------------------------------
    @property
    def run_file(self) -> Path:
        return self.path / "run.json"

    @property
    def state_file(self) -> Path:
        return self.path / "train_state.ckpt"

    @property
    def metrics_file(self) -> Path:
        return self.path / "metrics.ckpt"

    @property
    def population(self) -> Path:
        return self.path / "population"

    @property
    def curve_file(self) -> Path:
        return self.path / "learning_curve.png"

    def checkpoint(self, seed: int, k: int) -> Path:
        return self.population / checkpoint_name(seed, k)

    # -- the kept checkpoints -----------------------------------------------------------------------------
    def kept(self, seeds: Iterable[int] | None = None) -> dict[tuple[int, int], Path]:
        """Every kept checkpoint, ``(seed, k) -> path``, in (seed, k) order (``seeds``: only these seeds)."""
        wanted = None if seeds is None else {int(s) for s in seeds}
        found = {}
        for p in self.population.glob("seed*_ckpt*.ckpt") if self.population.is_dir() else ():
            key = parse_checkpoint_name(p)
            if key is not None and (wanted is None or key[0] in wanted):
                found[key] = p
        return dict(sorted(found.items()))

    def checkpoint_paths(self, final_only: bool = False) -> list[Path]:
        """The kept checkpoints in (seed, k) order (``final_only``: those of the last k); refused when none."""
        kept = self.kept()
        if not kept:
            raise RunDirError(f"{self.path}: no checkpoints in population/")
        if final_only:
            last = max(k for _, k in kept)
            return [p for (_, k), p in kept.items() if k == last]
        return list(kept.values())

    def has_checkpoints(self) -> bool:
        return bool(self.kept())

    # -- run.json -------------------------------------------------------------------------------------------
    def read_run(self) -> dict | None:
        """``run.json`` as written (None when there is none yet)."""
        return json.loads(self.run_file.read_text()) if self.run_file.exists() else None

    def write_run(self, meta: dict) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        self.run_file.write_text(json.dumps(meta, indent=1))

    def env_spec(self) -> EnvSpec:
        """What the run trained in: ``run.json``'s env spec (derived from its config for older runs), else the first
        kept checkpoint's."""
        run = self.read_run()
        return EnvSpec.from_metadata(run if run is not None else read_metadata(self.checkpoint_paths()[0]))
