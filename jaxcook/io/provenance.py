"""Where a results file came from: the git commit of the code that wrote it, whether that checkout had
uncommitted changes, the package version and the time, plus the run configs it read.

Every study's results JSON carries ``provenance()`` (``eval/styles_study.py``, ``eval/human_proxy.py``,
``eval/bc_seeds.py``), so a number on a page can be traced to the code and the settings that made it, and a
re-run (``benchmarks/study_check.py``) can tell drift from a changed config.
"""

from __future__ import annotations

import datetime
import json
import subprocess
import sys
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]  # the checkout holding jaxcook/ (an editable install)


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def git_state(root: str | Path = REPO) -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the git checkout at ``root``: the HEAD commit and whether a tracked file differs
    from it (untracked files, e.g. runs/ and results/, do not count); ``(None, None)`` outside a checkout."""
    head = _git(Path(root), "rev-parse", "HEAD")
    if head is None:
        return None, None
    status = _git(Path(root), "status", "--porcelain", "--untracked-files=no")
    return head.strip(), None if status is None else bool(status.strip())


def version() -> str | None:
    try:
        return metadata.version("jaxcook")
    except metadata.PackageNotFoundError:
        return None


def provenance(root: str | Path = REPO, **extra) -> dict:
    """``{"commit", "dirty", "jaxcook", "time", "argv", **extra}``: what made a results file (``time`` in UTC,
    ISO 8601; ``argv`` the command line). ``extra`` adds fields, e.g. ``runs=run_records(...)``."""
    commit, dirty = git_state(root)
    now = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)
    return {"commit": commit, "dirty": dirty, "jaxcook": version(), "time": now.isoformat(),
            "argv": list(sys.argv), **extra}


def run_records(run_dirs: Mapping[str, str | Path]) -> dict[str, dict | None]:
    """``{name: run.json}`` of training run directories (their config, seeds and partners, as the trainer wrote
    them); ``None`` for a directory without one."""
    out = {}
    for name, d in run_dirs.items():
        f = Path(d) / "run.json"
        out[name] = {"dir": str(d), **json.loads(f.read_text())} if f.exists() else None
    return out
