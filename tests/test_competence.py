"""Time to competence: the criterion on hand-made curves, and the benchmark's refusals before anything runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from jaxcook.io.cli import run_script
from jaxcook.rl.competence import first_competent

REPO = Path(__file__).resolve().parents[1]


def test_first_competent_needs_the_target_and_the_hold():
    steps = [100 * (i + 1) for i in range(8)]
    wall = [0.5 * (i + 1) for i in range(8)]
    # 210 at update 1 but the next three average 110: not yet; 200 at update 4, then 190, 185, 200
    returns = [50, 210, 100, 30, 200, 190, 185, 200]
    c = first_competent(steps, returns, wall, target=200, hold=3, floor=180)
    assert (c.update, c.env_steps, c.wall_s) == (4, 500, 2.5) and c.hold_mean == pytest.approx(575 / 3)
    # a run that reaches the target on its last update has nothing to hold with: not competent
    assert first_competent(steps, [0] * 7 + [250], wall, hold=3) is None
    # at the end of the run, a shorter hold counts what there is
    assert first_competent(steps, [0] * 6 + [250, 181], wall, hold=3).update == 6
    assert first_competent(steps, returns, wall, hold=0).update == 1
    assert first_competent(steps, [10] * 8, wall) is None
    with pytest.raises(ValueError, match="unequal"):
        first_competent(steps, returns[:-1], wall)


def _bench():
    spec = importlib.util.spec_from_file_location("time_to_competence", REPO / "benchmarks/time_to_competence.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_benchmark_refuses_a_checkout_without_the_ippo_script(tmp_path, capsys):
    for argv, says in ((["--jaxmarl-repo", str(tmp_path)], "no baselines/IPPO/ippo_ff_overcooked.py"),
                       ([], "--jaxmarl-repo PATH")):
        with pytest.raises(SystemExit) as e:
            run_script(_bench().main, argv + ["--out", str(tmp_path / "out")])
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1 and says in err[0], err
        assert not (tmp_path / "out").exists()  # refused before anything ran or was written
