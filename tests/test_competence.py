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


FAKE_SCRIPT = '''
import jax
import jax.numpy as jnp
import wandb

overcooked_layouts = {"cramped_room": None}


def make_train(config):
    def train(rng):
        def update(c, i):
            ret = jnp.where(i >= 20, 250.0, 10.0 * i)  # the target reached at update 20, and held
            jax.debug.callback(wandb.log, {"env_step": (i + 1) * 2048, "returned_episode_returns": ret})
            return c + 1, None
        n = int(config["TOTAL_TIMESTEPS"]) // 2048
        return {"metrics": jax.lax.scan(update, 0, jnp.arange(n))[0]}
    return train
'''


def test_the_ippo_runner_stops_once_competent_and_only_then(tmp_path):
    """--stop-when-competent: the IPPO script's program is aborted from its logging callback once the run is
    competent and the updates the rule reads are logged (a stand-in script, same interface as JaxMARL's)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from peers.jaxmarl_ippo_script import CONFIG, SCRIPT, run_ippo_script

    (tmp_path / SCRIPT).parent.mkdir(parents=True)
    (tmp_path / CONFIG).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / SCRIPT).write_text(FAKE_SCRIPT)
    (tmp_path / CONFIG).write_text('"TOTAL_TIMESTEPS": 2048000\n"ENV_KWARGS":\n  "layout": "coord_ring"\n')

    def rule(steps, rets, wall):
        c = first_competent(steps, rets, wall)
        return c is not None and len(rets) > c.update + 10

    full = run_ippo_script(tmp_path, total_timesteps=2048 * 60)
    assert not full["stopped"] and len(full["returns"]) == 60
    cut = run_ippo_script(tmp_path, total_timesteps=2048 * 1000, stop_when_competent=rule)
    assert cut["stopped"] and len(cut["returns"]) == 31  # competent at update 20, 10 more read, then stopped
    assert cut["returns"] == full["returns"][:31]
    assert first_competent(cut["env_steps"], cut["returns"], cut["wall_s"]).env_steps == 21 * 2048
    never = run_ippo_script(tmp_path, total_timesteps=2048 * 15, stop_when_competent=rule)
    assert not never["stopped"] and len(never["returns"]) == 15
