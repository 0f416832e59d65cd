"""The faces of jaxcook for other projects, each checked with that project's own code: PettingZoo's
``parallel_api_test``, Gymnasium's ``check_env``, the vector env against the per-game engine, and a jaxcook agent
playing inside the reference engine (overcooked 0.2.1's ``OvercookedEnv``) with the trajectory jaxcook's own
rollout produces from the same actions."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import reference_mdp

from jaxcook.agents.networks import make_network
from jaxcook.agents.policy import NetworkPolicy, ScriptedPolicy
from jaxcook.compat.core import FaceError
from jaxcook.env import Overcooked, make_params, reset_state, transition
from jaxcook.env.interop import state_arrays_from_dict

pytest.importorskip("pettingzoo")
pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from pettingzoo.test import parallel_api_test  # noqa: E402

from jaxcook.compat.gymnasium_env import OvercookedGymEnv, OvercookedVectorEnv  # noqa: E402
from jaxcook.compat.overcooked_ai_agent import JaxcookAgent  # noqa: E402
from jaxcook.compat.pettingzoo_env import OvercookedParallelEnv  # noqa: E402


def test_pettingzoo_parallel_api_test_passes():
    env = OvercookedParallelEnv("cramped_room", horizon=40, render_mode="rgb_array")
    parallel_api_test(env, num_cycles=100)
    obs, _ = env.reset(seed=3)
    assert set(obs) == {"agent_0", "agent_1"} and obs["agent_0"].shape == (96,) and obs["agent_0"].dtype == np.float32
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (4 * 32, 5 * 32, 3)
    for _ in range(40):
        obs, rew, term, trunc, info = env.step({"agent_0": 4, "agent_1": 4})
    assert all(trunc.values()) and not any(term.values()) and env.agents == [] and info["agent_1"]["timestep"] == 40
    with pytest.raises(FaceError, match="call reset"):
        env.step({"agent_0": 4, "agent_1": 4})
    env.reset()
    with pytest.raises(FaceError, match=r"agent_1: action out of range: 6; actions are integers 0\.\.5"):
        env.step({"agent_0": 0, "agent_1": 6})
    with pytest.raises(FaceError, match=r"missing \['agent_1'\]"):
        env.step({"agent_0": 0})


def test_gymnasium_check_env_passes_and_seeding_reproduces():
    env = OvercookedGymEnv("cramped_room", horizon=30, render_mode="rgb_array", random_start=True)
    check_env(env, skip_render_check=False)
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 6, (30, 2))

    def episode(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in acts:
            obs, r, term, trunc, info = env.step(a)
            out.append(obs)
        assert trunc and not term
        return np.stack(out)

    a, b, c = episode(7), episode(7), episode(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[0], c[0])  # another seed, other random start cells
    assert env.render().shape == (4 * 32, 5 * 32, 3)
    with pytest.raises(FaceError, match="ended at its horizon"):
        env.step(np.array([0, 0]))
    env.reset()
    with pytest.raises(FaceError, match=r"action out of range: \[7\]"):
        env.step(np.array([0, 7]))
    with pytest.raises(FaceError, match=r"shape \(2,\)"):
        env.step(3)


def test_the_vector_env_is_the_per_game_engine_with_same_step_autoreset():
    n, horizon = 3, 12
    vec = OvercookedVectorEnv(n, obs="lossless26", obs_dtype=np.int8, horizon=horizon, render_mode="rgb_array")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (n, 2, 5, 4, 26) and vec.observation_space.contains(obs)
    params = make_params("cramped_room", horizon=horizon)
    env = Overcooked(obs="lossless26")
    acts = np.random.default_rng(1).integers(0, 6, (horizon, n, 2))

    @jax.jit
    def per_game(actions):  # jaxcook's per-game engine, vmapped: (reached obs, sparse reward) per step
        def body(s, a):
            s2, inf = jax.vmap(transition, in_axes=(0, 0, None))(s, a, params)
            return s2, (jax.vmap(env.observe, in_axes=(0, None))(s2, params), inf.sparse_by_player.sum(-1))

        s0 = jax.vmap(lambda _: reset_state(jax.random.PRNGKey(0), params))(jnp.arange(n))
        return jax.lax.scan(body, s0, actions)[1], jax.vmap(env.observe, in_axes=(0, None))(s0, params)

    (reached, rewards), first = jax.tree.map(np.asarray, per_game(jnp.asarray(acts, jnp.int32)))
    np.testing.assert_array_equal(obs, first)
    for t, a in enumerate([*acts, acts[0]]):  # a whole game, then the first step of the next
        obs, rew, term, trunc, info = vec.step(a)
        u = t % horizon
        np.testing.assert_array_equal(info["final_obs"], reached[u])  # the observation of the state reached
        np.testing.assert_array_equal(rew, rewards[u])
        assert trunc.tolist() == [u + 1 == horizon] * n and not term.any()
        np.testing.assert_array_equal(obs, first if u + 1 == horizon else reached[u])  # reset in the same step
    frames = vec.render()
    assert len(frames) == n and frames[0].shape == (4 * 32, 5 * 32, 3)
    with pytest.raises(FaceError, match=r"shape \(3, 2\)"):
        vec.step(np.zeros((2, 2), int))
    with pytest.raises(FaceError, match="out of range"):
        vec.step(np.full((3, 2), -1))


def test_a_jaxcook_agent_plays_in_the_reference_engine_as_jaxcook_plays():
    from overcooked.mdp.overcooked_env import OvercookedEnv

    layout, horizon = "cramped_room", 120
    params = make_params(layout)
    net = make_network("mlp", hidden=(16,))
    net_params = net.init(jax.random.PRNGKey(1), jnp.zeros((1, 96)))
    agents = [JaxcookAgent(NetworkPolicy(net, "featurized96"), net_params, layout, seed=2, agent_index=0),
              JaxcookAgent(ScriptedPolicy(epsilon=0.2), (), layout, seed=3, agent_index=1)]
    mdp = reference_mdp(layout, "2019")
    env = OvercookedEnv.from_mdp(mdp, horizon=horizon, info_level=0)
    terrain = np.asarray(params.layout.terrain)
    index = {a: i for i, a in enumerate(__import__("overcooked").Action.INDEX_TO_ACTION)}
    actions, ref_states, probs, reward = [], [], [], 0.0
    done = False
    while not done:
        (a0, i0), (a1, i1) = agents[0].action(env.state), agents[1].action(env.state)
        probs.append(i0["action_probs"])
        assert i1["action_probs"].tolist() == list(np.eye(6)[index[a1]])  # a policy without probs: one-hot
        state, r, done, info = env.step((a0, a1), [i0, i1])
        actions.append((index[a0], index[a1]))
        ref_states.append(state_arrays_from_dict(state.to_dict(), terrain))
        reward += r
    assert len(actions) == horizon and reward > 0  # the scripted cook delivers

    def body(s, a):
        s2, inf = transition(s, a, params)
        return s2, (s2, inf.sparse_by_player.sum(), Overcooked(obs="featurized96").observe(s, params)[0])

    _, (ours, rewards, obs0) = jax.lax.scan(body, reset_state(jax.random.PRNGKey(0), params),
                                            jnp.asarray(actions, jnp.int32))
    for key in ref_states[0]:
        np.testing.assert_array_equal(np.asarray(getattr(ours, key)), np.stack([s[key] for s in ref_states]),
                                      err_msg=key)
    assert float(rewards.sum()) == reward
    # the probabilities the agent reported are its network's on jaxcook's own observation of each state
    np.testing.assert_allclose(np.stack(probs), np.asarray(net.apply(net_params, obs0)[0].probs), rtol=1e-5)
    chosen = np.asarray(actions)[:, 0]
    assert np.all(np.stack(probs)[np.arange(horizon), chosen] > 0)
    agents[0].reset()
    with pytest.raises(ValueError, match="set_agent_index"):
        agents[0].action(env.state)
