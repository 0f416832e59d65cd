"""jaxcook's JaxMARL face (``jaxcook.compat.jaxmarl_env``): JaxMARL's ``MultiAgentEnv`` contract, checked without
jaxmarl installed: agents and spaces, shapes and dtypes, rewards and dones with ``__all__``, auto-reset as JaxMARL's
``step`` does it, jit and vmap; and the one-line change that runs JaxMARL's IPPO script on it."""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from script_helpers import REPO

from jaxcook.compat.jaxmarl_env import JaxMARLOvercooked, grid_from_jaxmarl_layout, make
from jaxcook.env import make_params, reset_state, transition
from jaxcook.env.observations import lossless26

HORIZON = 20


@pytest.fixture(scope="module")
def env():
    return make("overcooked", layout="cramped_room", max_steps=HORIZON)


@pytest.fixture(scope="module")
def rollout(env):
    """jit(vmap(scan(env.step))) over 3 envs x 2 horizons + 1 steps of random actions, from JaxMARL-style code."""
    n, t = 3, 2 * HORIZON + 1

    @jax.jit
    def run(key):
        k0, k1 = jax.random.split(key)
        obs, state = jax.vmap(env.reset)(jax.random.split(k0, n))

        def body(carry, k):
            state, _ = carry
            ka, ks = jax.random.split(k)
            acts = {a: jax.vmap(env.action_space(a).sample)(jax.random.split(jax.random.fold_in(ka, i), n))
                    for i, a in enumerate(env.agents)}
            obs, state2, rew, dones, infos = jax.vmap(env.step)(jax.random.split(ks, n), state, acts)
            return (state2, obs), (acts, obs, rew, dones, infos, state2.time)

        return obs, state, jax.lax.scan(body, (state, obs), jax.random.split(k1, t))[1]

    return run(jax.random.PRNGKey(0))


def test_the_interface(env):
    assert env.agents == ["agent_0", "agent_1"] and env.num_agents == 2 and env.num_actions == 6
    assert env.name == "Overcooked" and env.height == 4 and env.width == 5
    for a in env.agents:
        assert env.observation_space(a).shape == (4, 5, 26) and env.observation_space(a).dtype == jnp.uint8
        assert env.action_space(a).n == 6 and env.action_space(a) is env.action_spaces[a]
    obs, state = env.reset(jax.random.PRNGKey(1))
    assert set(obs) == set(env.agents) and obs["agent_0"].shape == (4, 5, 26) and obs["agent_0"].dtype == jnp.uint8
    assert bool(env.observation_space("agent_0").contains(obs["agent_0"]))
    # JaxMARL's array layout: jaxcook's lossless26 [W, H, 26] with x and y swapped, each player's view its own
    both = np.asarray(jax.jit(lossless26)(state, make_params("cramped_room", horizon=HORIZON)))
    np.testing.assert_array_equal(np.asarray(obs["agent_1"]), both[1].transpose(1, 0, 2))
    assert np.asarray(obs["agent_0"])[2, 1, 0] == 1  # player 0 starts at x=1, y=2 (the 2019 start cell)
    assert all(v.tolist() == [True] * 6 for v in env.get_avail_actions(state).values())
    other = make("overcooked", layout="coord_ring", obs="featurized96")  # JaxMARL's layout name, jaxcook's obs
    assert other.observation_space("agent_0").shape == (96,) and other.height == 5


def test_steps_dones_and_auto_reset(env, rollout):
    obs0, state0, (acts, obs, rew, dones, infos, time) = jax.tree.map(np.asarray, rollout)
    assert set(dones) == {"agent_0", "agent_1", "__all__"} and rew["agent_0"].dtype == np.float32
    ends = np.arange(1, 2 * HORIZON + 2) % HORIZON == 0  # the steps that reach max_steps
    for k in dones:
        assert (dones[k] == ends[:, None]).all(), k
    assert (time == np.where(ends, 0, np.arange(1, 2 * HORIZON + 2) % HORIZON)[:, None]).all()  # reset on the spot
    np.testing.assert_array_equal(obs["agent_0"][HORIZON - 1], obs0["agent_0"])  # the done step shows the new game
    np.testing.assert_array_equal(rew["agent_0"], rew["agent_1"])
    # against jaxcook's own engine, env 0: rewards (team sparse) and each player's own shaped reward
    params = make_params("cramped_room", horizon=HORIZON)
    start = reset_state(jax.random.PRNGKey(0), params)

    def body(s, a):
        s, info = transition(s, a, params)
        s = jax.tree.map(lambda x, y: jnp.where(s.time >= HORIZON, x, y), start, s)
        return s, (info.sparse_by_player.sum(), info.shaped_by_player)

    joint = jnp.stack([acts["agent_0"][:, 0], acts["agent_1"][:, 0]], -1).astype(jnp.int32)
    want_r, want_sh = jax.jit(lambda j: jax.lax.scan(body, start, j)[1])(joint)
    np.testing.assert_array_equal(rew["agent_0"][:, 0], np.asarray(want_r))
    np.testing.assert_array_equal(np.stack([infos["shaped_reward"]["agent_0"][:, 0],
                                            infos["shaped_reward"]["agent_1"][:, 0]], -1), np.asarray(want_sh))


def test_bad_actions_say_so(env):
    _, state = env.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"agent_1: action out of range: \[9\]"):
        env.step(jax.random.PRNGKey(0), state, {"agent_0": 0, "agent_1": 9})
    with pytest.raises(ValueError, match="keyed"):
        env.step(jax.random.PRNGKey(0), state, {"agent_0": 0})
    with pytest.raises(ValueError, match="unknown observation"):
        JaxMARLOvercooked(obs="pixels")
    with pytest.raises(ValueError, match="'overcooked' only"):
        make("hanabi")


def test_a_jaxmarl_layout_dict_becomes_its_grid():
    # JaxMARL's cramped_room as its overcooked_layouts stores it (flat indices into a 5 x 4 grid)
    d = {"height": 4, "width": 5, "wall_idx": np.array([0, 1, 2, 3, 4, 5, 9, 10, 14, 15, 16, 17, 18, 19]),
         "agent_idx": np.array([6, 8]), "goal_idx": np.array([18]), "plate_pile_idx": np.array([16]),
         "onion_pile_idx": np.array([5, 9]), "pot_idx": np.array([2])}
    assert grid_from_jaxmarl_layout(d) == ["XXPXX", "O1 2O", "X   X", "XDXSX"]
    env = JaxMARLOvercooked(layout=d)
    assert np.asarray(env.reset(jax.random.PRNGKey(0))[0]["agent_0"])[1, 1, 0] == 1  # JaxMARL's start cell


def test_the_ippo_script_changes_one_line(tmp_path):
    sys.path.insert(0, str(REPO / "benchmarks"))
    from peers.jaxmarl_ippo_script import JAXCOOK_LINE, JAXMARL_LINE, PeerError, script_source

    script = tmp_path / "baselines/IPPO/ippo_ff_overcooked.py"
    script.parent.mkdir(parents=True)
    script.write_text(f"import jaxmarl\n\ndef get_rollout(config):\n{JAXMARL_LINE}\n\ndef make_train(config):\n"
                      f"{JAXMARL_LINE}\n    return env\n")
    old, new = script.read_text().splitlines(), script_source(tmp_path, "jaxcook").splitlines()
    assert [i for i, (x, y) in enumerate(zip(old, new)) if x != y] == [6] and len(old) == len(new)
    assert new[6] == JAXCOOK_LINE
    config = {"ENV_NAME": "overcooked", "ENV_KWARGS": {"layout": "cramped_room", "max_steps": 10}}
    scope = {}
    exec("\n".join(new[5:]), scope)  # the changed make_train builds jaxcook's face
    assert isinstance(scope["make_train"](config), JaxMARLOvercooked)
    script.write_text("def make_train(config):\n    env = something_else()\n")
    with pytest.raises(PeerError, match="does not start with the line"):
        script_source(tmp_path, "jaxcook")
