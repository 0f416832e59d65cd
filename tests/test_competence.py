"""Time to competence: the criterion on hand-made curves, and the benchmark's refusals before anything runs."""

from __future__ import annotations

import pytest
from script_helpers import fails

from jaxcook.rl.competence import first_competent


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


def test_the_benchmark_refuses_a_checkout_without_the_ippo_script(tmp_path, capsys):
    for argv, says in ((["--jaxmarl-repo", str(tmp_path)], "no baselines/IPPO/ippo_ff_overcooked.py"),
                       ([], "--jaxmarl-repo PATH")):
        last = fails("benchmarks/time_to_competence.py", argv + ["--out", str(tmp_path / "out")], capsys,
                     one_line=True)
        assert says in last
        assert not (tmp_path / "out").exists()  # refused before anything ran or was written


def test_the_benchmark_refuses_a_bad_config_override(tmp_path, capsys):
    for bad, says in (("learning_rate=1e-3", "KEY a PPO config field"), ("num_envs=many", "is not a int"),
                      ("hidden", "KEY=VALUE")):
        last = fails("benchmarks/time_to_competence.py", ["--no-peer", "--set", bad, "--out", str(tmp_path / "out")],
                     capsys, one_line=True)
        assert says in last
        assert not (tmp_path / "out").exists()
