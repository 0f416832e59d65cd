"""Loading a project script (``train/``, ``eval/``, ``cluster/``, ``benchmarks/``) as a module, and running its
``main`` through the command-line edge as a user would meet a refusal."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from jaxcook.io.cli import run_script

REPO = Path(__file__).resolve().parents[1]


def load_script(rel: str):
    """The script at ``REPO/rel`` as a module (its ``main`` not run)."""
    path = REPO / rel
    spec = importlib.util.spec_from_file_location(f"script_{path.stem}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def fails(rel: str, argv: list[str], capsys, one_line: bool = False) -> str:
    """Run a script's main through the CLI edge; return its last stderr line, asserting status 2, no traceback
    and an ``error:`` line (``one_line``: and nothing else on stderr)."""
    with pytest.raises(SystemExit) as e:
        run_script(load_script(rel).main, argv)
    err = capsys.readouterr().err
    assert e.value.code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert "error:" in lines[-1]
    if one_line:
        assert len(lines) == 1, lines
    return lines[-1]
