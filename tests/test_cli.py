"""The command line as people expect it: a bad argument or input ends with one line naming it on stderr and
exit status 2, no traceback; every script answers ``--help``."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest
from script_helpers import REPO, fails, load_script

from jaxcook.io.cli import fraction, nonnegative_int, positive_int, run_script

SCRIPTS = sorted(p for d in ("train", "cluster", "eval", "benchmarks") for p in (REPO / d).glob("*.py"))


def test_argument_types():
    assert positive_int("3") == 3 and positive_int("1e6") == 1_000_000
    assert nonnegative_int("0") == 0 and fraction("0.25") == 0.25
    for parse, bad in ((positive_int, "0"), (positive_int, "-2"), (positive_int, "1.5"), (positive_int, "x"),
                       (nonnegative_int, "-1"), (fraction, "1.5"), (fraction, "nan")):
        with pytest.raises(argparse.ArgumentTypeError, match="expected"):
            parse(bad)


def test_bad_arguments_name_themselves(capsys, tmp_path):
    assert "argument --seeds: expected a positive integer, got 0" in fails("train/selfplay.py", ["--seeds", "0"],
                                                                             capsys)
    assert "unknown layout name 'nowhere'" in fails(
        "train/fcp.py", ["--layout", "nowhere", "--run-dir", str(tmp_path / "fcp")], capsys)
    assert "total_env_steps must be >= 1" in fails(
        "train/selfplay.py", ["--total-env-steps", "-5", "--run-dir", str(tmp_path / "sp")], capsys)
    assert "no checkpoints in population/" in fails(
        "eval/crossplay.py", ["--agents", str(tmp_path), "--partners", str(tmp_path)], capsys)
    assert "pyproject.toml: not a coop.json from train/coop.py (not JSON" in fails("eval/aa_study.py", [
        "--coop", str(REPO / "pyproject.toml"), "--sp", str(tmp_path), "--heldout", str(tmp_path)], capsys)
    assert "--biased-reward none trains ordinary agents" in fails(
        "train/biased.py", ["--population", str(tmp_path), "--biased-reward", "none"], capsys)
    assert "no checkpoints in population/" in fails("train/biased.py", ["--population", str(tmp_path)], capsys)
    assert "--rules: 'mix:x' is RULE, RULE:SHARPEN" in fails("eval/aa_study.py", [
        "--coop", str(REPO / "pyproject.toml"), "--sp", str(tmp_path), "--heldout", str(tmp_path), "--rules", "mix:x"],
        capsys)
    assert "human_share is a share in [0, 1], got 1.5" in fails("train/coop.py", [
        "--population", str(tmp_path), "--archetypes", str(tmp_path / "a.json"), "--playdata", str(tmp_path / "p"),
        "--human-share", "1.5"], capsys)
    missing = fails("cluster/archetypes.py", ["--data", str(tmp_path / "none")], capsys)
    assert "none.npz" in missing
    assert not any(tmp_path.glob("fcp/**/*.ckpt")) and not (tmp_path / "sp" / "train_state.ckpt").exists()


def test_interrupt_says_what_is_kept(capsys):
    def main(argv):
        raise KeyboardInterrupt

    with pytest.raises(SystemExit) as e:
        run_script(main, [])
    assert e.value.code == 130 and "resume" in capsys.readouterr().err


def test_a_real_process_prints_one_line_and_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "train/fcp.py"), "--layout", "nowhere", "--run-dir",
                        str(tmp_path / "r")], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("fcp.py: error: unknown layout name 'nowhere'")


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_script_answers_help(path, capsys):
    with pytest.raises(SystemExit) as e:
        load_script(str(path.relative_to(REPO))).main(["--help"])
    assert e.value.code == 0 and "usage:" in capsys.readouterr().out
