"""The functional API: reset/step, auto-reset, mixed-layout batches, observations, interop, bad input."""

import ast

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import human_data_path
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxcook.env import (
    CLASSIC_LAYOUTS,
    Obj,
    Overcooked,
    StateDictError,
    make_batched_params,
    make_params,
    reset_state,
    state_from_dict,
    state_to_dict,
    transition,
)
from jaxcook.env.interop import parse_state_string, python_literal
from jaxcook.env.observations import LOSSLESS20_CHANNELS, LOSSLESS26_CHANNELS

KEY = jax.random.PRNGKey(0)


def test_readme_example_runs():
    env = Overcooked(obs="lossless26")
    params = make_params("cramped_room")
    obs, state = env.reset(KEY, params)
    step = jax.jit(env.step)
    total = 0.0
    for t in range(400):
        key = jax.random.fold_in(KEY, t)
        actions = jax.random.randint(key, (2,), 0, env.num_actions)
        obs, state, reward, done, info = step(key, state, actions, params)
        total += float(reward)
    assert bool(done) and int(state.time) == 0  # the 400th step ended the game and reset it
    chex.assert_shape(obs, (2, 5, 4, 26))


@pytest.mark.parametrize("name,shape", [("lossless26", (2, 5, 4, 26)), ("lossless20", (2, 5, 4, 20)),
                                        ("featurized96", (2, 96)), ("featurized62", (2, 62)),
                                        ("featurized96_fixed", (2, 96)), ("featurized62_fixed", (2, 62))])
def test_observation_shapes_and_finiteness(name, shape):
    env = Overcooked(obs=name, obs_dtype=jnp.float32)
    obs, _ = env.reset(KEY, make_params("cramped_room"))
    chex.assert_shape(obs, shape)
    chex.assert_tree_all_finite(obs)
    assert len(LOSSLESS26_CHANNELS) == 26 and len(LOSSLESS20_CHANNELS) == 20


def test_lossless_is_player_symmetric():
    env = Overcooked()
    obs, _ = env.reset(KEY, make_params("cramped_room"))
    o = np.asarray(obs)
    np.testing.assert_array_equal(o[0][..., 0], o[1][..., 1])  # self/other location planes swap
    np.testing.assert_array_equal(o[0][..., 10:], o[1][..., 10:])  # map and object planes are shared


def test_autoreset_resets_only_finished_envs_and_keeps_final_state():
    env = Overcooked()
    params = make_params("cramped_room", horizon=5)
    keys = jax.random.split(KEY, 3)
    _, state = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, params)  # jitted: eager runs op by op
    state = state.replace(time=jnp.array([0, 3, 4], jnp.int32))  # env 2 finishes on this step
    acts = jnp.array([[1, 1], [4, 4], [1, 4]], jnp.int32)
    obs, nxt, reward, done, info = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))(keys, state, acts, params)
    assert done.tolist() == [False, False, True]
    assert nxt.time.tolist() == [1, 4, 0]
    assert info.final_state.time.tolist() == [1, 4, 5]
    np.testing.assert_array_equal(np.asarray(nxt.pos[2]), np.asarray(params.layout.start_pos))
    final_obs = jax.jit(jax.vmap(env.final_observation, in_axes=(0, None)))(info, params)
    assert final_obs.shape == obs.shape
    fresh_obs, fresh = jax.jit(env.reset)(KEY, params)
    np.testing.assert_array_equal(np.asarray(obs[2]), np.asarray(fresh_obs))
    assert int(nxt.event_counts[2].sum()) == 0 and float(nxt.sparse_return[2]) == 0.0


@pytest.mark.parametrize("random_start", [False, True])
def test_step_with_final_observation_equals_step_and_final_observation(random_start):
    """The trainer's step (reset by selection with the fixed start cells) gives exactly what ``step`` and
    ``final_observation`` give, on steps where a game goes on and where one ends, vmapped and jitted."""
    env = Overcooked(obs="featurized96", random_start=random_start)
    params = make_params("cramped_room", horizon=5)
    keys = jax.random.split(KEY, 3)
    acts = jnp.array([[1, 1], [4, 4], [1, 5]], jnp.int32)

    @jax.jit  # one program, the reset in it (run eagerly, the featurized reset is compiled op by op)
    def both(keys, acts):
        _, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
        state = state.replace(time=jnp.array([0, 3, 4], jnp.int32))  # env 2 finishes on this step
        want = jax.vmap(env.step, in_axes=(0, 0, 0, None))(keys, state, acts, params)
        final = jax.vmap(env.final_observation, in_axes=(0, None))(want[4], params)
        got = jax.vmap(env.step_with_final_observation, in_axes=(0, 0, 0, None))(keys, state, acts, params)
        return (*want, final), got

    want, got = both(keys, acts)
    assert np.asarray(got[3]).tolist() == [False, False, True]
    for w, g in zip(jax.tree.leaves(want), jax.tree.leaves(got)):
        np.testing.assert_array_equal(w, g)


def test_step_compiles_once():
    env = Overcooked()
    params = make_params("cramped_room")

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(key, state, actions, params):
        return env.step(key, state, actions, params)

    _, state = env.reset(KEY, params)
    for t in range(3):
        _, state, *_ = step(KEY, state, jnp.array([t % 6, 5], jnp.int32), params)
    # other constants and rule sets are data: same compiled step
    _, state, *_ = step(KEY, state, jnp.array([0, 5], jnp.int32), make_params("cramped_room", "interact", cook_time=7))


def test_dtypes_are_stable_through_cond():
    params = make_params("cramped_room")
    s0 = reset_state(KEY, params)
    s1, _ = transition(s0, jnp.array([5, 5], jnp.int32), params)
    out = jax.lax.cond(True, lambda: s0, lambda: s1)  # raises if any leaf's dtype/shape changed in a step
    chex.assert_trees_all_equal_dtypes(out, s1)


MIXED_OBS = ("lossless26", "lossless20", "featurized96", "featurized62")
MIXED_RULES = ("2019", "interact", "2019", "interact", "2019")


def _mixed_roll(params, acts):
    """A rollout (auto-reset) with every observation of MIXED_OBS of each step's state, as ``Overcooked(obs).step``
    returns it (``observe`` of the state it returns)."""
    env = Overcooked(obs=MIXED_OBS[0])
    _, s = env.reset(KEY, params)

    def body(s, a):
        obs_, s, r, d, info = env.step(KEY, s, a, params)
        obs_all = {name: Overcooked(obs=name).observe(s, params) for name in MIXED_OBS[1:]}
        return s, ({MIXED_OBS[0]: obs_, **obs_all}, r, s.pos, d)

    return jax.lax.scan(body, s, acts)[1]


@pytest.fixture(scope="module")
def mixed_rollouts():
    """(mixed batch, [each layout alone]) rollouts: one compiled program per grid serves all four observations."""
    batched = make_batched_params(CLASSIC_LAYOUTS, rules=list(MIXED_RULES), horizon=60)
    rng = np.random.default_rng(0)
    actions = jnp.asarray(rng.integers(0, 6, (70, len(CLASSIC_LAYOUTS), 2)), jnp.int32)  # crosses the horizon
    mixed = jax.jit(jax.vmap(_mixed_roll, in_axes=(0, 1)))(batched, actions)
    single = jax.jit(_mixed_roll)
    alone = [(make_params(name, rule, horizon=60), single(make_params(name, rule, horizon=60), actions[:, i]))
             for i, (name, rule) in enumerate(zip(CLASSIC_LAYOUTS, MIXED_RULES))]
    return mixed, alone


@pytest.mark.parametrize("obs", MIXED_OBS)
def test_mixed_layout_batch_equals_each_layout_alone(obs, mixed_rollouts):
    (obs_b, r_b, pos_b, d_b), alone = mixed_rollouts
    for i, (single, (obs_s, r_s, pos_s, d_s)) in enumerate(alone):
        got, want = np.asarray(obs_b[obs][i]), np.asarray(obs_s[obs])
        if obs.startswith("lossless"):
            w, h = (int(v) for v in single.layout.size)
            np.testing.assert_array_equal(got[:, :, :w, :h], want)
            assert not got[:, :, w:].any() and not got[:, :, :, h:].any()  # padding is 0 in every channel
        else:
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(np.asarray(r_b[i]), np.asarray(r_s))
        np.testing.assert_array_equal(np.asarray(pos_b[i]), np.asarray(pos_s))
        assert np.asarray(d_s).sum() == 1


def test_batched_params_need_one_rule_set_per_layout():
    with pytest.raises(ValueError, match="2 rule sets for 5 layouts"):
        make_batched_params(CLASSIC_LAYOUTS, rules=["2019", "interact"])


def test_out_of_range_actions_inside_jit_are_stay():
    params = make_params("cramped_room")
    s0 = reset_state(KEY, params)
    step = jax.jit(transition)
    for bad in (-1, 6, 99):
        s1, _ = step(s0, jnp.array([bad, bad], jnp.int32), params)
        s_stay, _ = step(s0, jnp.array([4, 4], jnp.int32), params)
        jax.tree.map(np.testing.assert_array_equal, s1, s_stay)


def test_random_start_option():
    env = Overcooked(random_start=True)
    params = make_params("counter_circuit")
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(KEY, 64), params)
    pos = np.asarray(states.pos)
    terrain = np.asarray(params.layout.terrain)
    assert (terrain[pos[..., 1], pos[..., 0]] == 0).all()
    assert (pos[:, 0] != pos[:, 1]).any(axis=-1).all()
    assert len({tuple(p) for p in pos[:, 0]}) > 5 and len(set(np.asarray(states.dir).ravel().tolist())) == 4
    _, fixed = jax.jit(Overcooked().reset)(KEY, params)
    assert np.asarray(fixed.pos).tolist() == [[3, 3], [3, 1]] and np.asarray(fixed.dir).tolist() == [0, 0]


@pytest.mark.parametrize(
    "actions,message",
    [
        (jnp.array([1, 2, 3]), r"shape \(\.\.\., 2\)"),
        (jnp.array(1), r"shape \(\.\.\., 2\)"),
        (jnp.array([0, 6]), r"in 0\.\.5"),
        (jnp.array([-1, 0]), r"in 0\.\.5"),
        (jnp.array([0.0, 1.0]), "integers"),
        (jnp.array([[0, 1], [1, 1]]), "one joint action"),
    ],
)
def test_bad_actions_raise(actions, message):
    env = Overcooked()
    params = make_params("cramped_room")
    _, state = env.reset(KEY, params)
    with pytest.raises(ValueError, match=message):
        env.step(KEY, state, actions, params)


def test_bad_actions_shape_raises_inside_jit():
    env = Overcooked()
    params = make_params("cramped_room")
    _, state = env.reset(KEY, params)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 2\)"):
        jax.jit(env.step)(KEY, state, jnp.array([1, 2, 3]), params)


def test_unknown_names_raise():
    with pytest.raises(ValueError, match="unknown observation"):
        Overcooked(obs="pixels")
    with pytest.raises(ValueError, match="unknown rule set"):
        make_params("cramped_room", rules="2020")
    with pytest.raises(ValueError, match="unknown EnvParams field"):
        make_params("cramped_room", cooktime=3)


# ---- interop with the reference's state dicts


def test_state_dict_roundtrip_both_formats():
    params = make_params("asymmetric_advantages")
    from jaxcook.agents.scripted import scripted_joint_action

    def body(s, t):
        s, _ = transition(s, scripted_joint_action(jax.random.fold_in(KEY, t), s, params, 0.2), params)
        return s, s

    # the scripted cook's 150 steps in one compiled scan; the dicts are then made from each step's state
    _, states = jax.jit(lambda s0: jax.lax.scan(body, s0, jnp.arange(150)))(reset_state(KEY, params))
    states = jax.tree.map(np.asarray, states)
    seen_soup = False
    for t in range(150):
        s = jax.tree.map(lambda x, t=t: x[t], states)
        for fmt in ("current", "2019"):
            back = state_from_dict(state_to_dict(s, params, fmt), params)
            for f in ("pos", "dir", "held", "held_soup", "obj", "soup_onions", "soup_tomatoes", "soup_tick"):
                np.testing.assert_array_equal(getattr(back, f), getattr(s, f), err_msg=f"{fmt} {f} step {t}")
        seen_soup |= bool((np.asarray(s.obj) == Obj.SOUP).any())
    assert seen_soup


def test_reference_state_loads_and_goes_back():
    from overcooked.mdp.overcooked_mdp import OvercookedState
    from reference import reference_mdp

    params = make_params("cramped_room")
    mdp = reference_mdp("cramped_room", "2019")
    ref_state = mdp.get_standard_start_state()
    s = state_from_dict(ref_state.to_dict(), params)
    again = OvercookedState.from_dict(state_to_dict(s, params, "current"))
    assert again == ref_state


def test_human_data_state_string_roundtrip():
    import pandas as pd

    df = pd.read_pickle(human_data_path("train"))
    rows = df[df.layout_name == "random3"].iloc[::97]
    params = make_params("random3")
    for text in rows["state"]:
        d = parse_state_string(text)
        s = state_from_dict(text, params)
        back = state_to_dict(s, params, "2019")
        assert [p["position"] for p in back["players"]] == [p["position"] for p in d["players"]]
        assert set(back["objects"]) == set(d["objects"])
        for key, obj in d["objects"].items():
            assert back["objects"][key]["name"] == obj["name"]
            if obj["name"] == "soup":
                want = list(obj["state"])
                want[2] = min(want[2], 20)  # the web game counts past 20; the engine caps it
                assert back["objects"][key]["state"] == want


def _literal_or_error(parse, text):
    try:
        value = parse(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return "error"
    return type(value).__name__, repr(value)


@pytest.mark.parametrize("text", [
    "{'a': [1, -2, 3.5, 1e5, 1E400], 'b': {'c': None, 'd': True, 'e': False}}",
    "{'name': 'None', 'x': 'True or False'}",
    "(1, 2)", "[1, 2,]", "{'a': true}", "{'a': null}", "{'a': NaN}", "[Infinity]", "[-Infinity]", "{1, 2}", "{1: 2}",
    "'a' 'b'", "[01]", "[1_000]", "[+1]", "[.5]", "[5.]", "{'a': 'it\\'s'}", "-1", "''", "[]", "{'k': 'a\"b'}",
    "[nullx]", "[None, Nonex]", "[xTrue]", "{'a': 1} # c", "", "   ", "[1, 2", "{'a': 'tab\there'}", "[-0.0, -0]",
    "{'a': 1, 'a': 2}", "[ 1 ,\n 2 ]", "[True]", "[false]",
])
def test_python_literal_reads_what_literal_eval_reads(text):
    """The json fast path of the human-data parser gives literal_eval's value, type for type, or its refusal."""
    assert _literal_or_error(python_literal, text) == _literal_or_error(ast.literal_eval, text)


_LITERALS = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    | st.tuples(inner, inner), max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(_LITERALS)
def test_python_literal_equals_literal_eval_on_random_literals(value):
    text = repr(value)
    assert _literal_or_error(python_literal, text) == _literal_or_error(ast.literal_eval, text)


def test_python_literal_equals_literal_eval_on_the_human_data():
    import pandas as pd

    df = pd.read_pickle(human_data_path("test"))
    texts = list(df["state"].iloc[::41]) + list(df["joint_action"].unique())
    assert texts
    for text in texts:
        assert python_literal(text) == ast.literal_eval(text), text


def _good_dict():
    return {
        "players": [
            {"position": (1, 2), "orientation": (0, -1), "held_object": None},
            {"position": (3, 1), "orientation": (0, -1), "held_object": None},
        ],
        "objects": [],
    }


@pytest.mark.parametrize(
    "mutate,message",
    [
        (lambda d: d.pop("players"), "no 'players'"),
        (lambda d: d["players"].pop(), "exactly 2 players"),
        (lambda d: d["players"][0].update(position=(0, 0)), "not on a floor cell"),
        (lambda d: d["players"][0].update(position=(9, 9)), "not on a floor cell"),
        (lambda d: d["players"][1].update(position=(1, 2)), "both players stand on"),
        (lambda d: d["players"][0].update(orientation=(1, 1)), "orientation"),
        (lambda d: d["players"][0].update(held_object={"name": "pizza"}), "unknown object 'pizza'"),
        (lambda d: d["objects"].append({"name": "onion", "position": (2, 2)}), "not on a counter or pot"),
        (lambda d: d["objects"].append({"name": "onion", "position": (2, 0)}), "not a soup"),
        (lambda d: d["objects"].append({"name": "soup", "position": (2, 0), "state": ["onion", 5, 0]}), "0..3 items"),
        (lambda d: d["objects"].extend([{"name": "dish", "position": (0, 0)}] * 2), "two objects"),
        (lambda d: d["objects"].append({"name": "soup", "position": (2, 0)}), "neither 'state'"),
        (lambda d: d["objects"].append({"name": "soup", "position": (2, 0), "_ingredients": [{"name": "onion"}],
                                        "cooking_tick": 300}), "cooking_tick 300 outside"),
        (lambda d: d.update(timestep=-3), "timestep must be"),
    ],
)
def test_malformed_state_dicts_name_the_problem(mutate, message):
    params = make_params("cramped_room")
    d = _good_dict()
    mutate(d)
    with pytest.raises(StateDictError, match=message):
        state_from_dict(d, params)


def test_unparseable_state_string():
    with pytest.raises(StateDictError, match="not a Python literal"):
        state_from_dict("{'players': [", make_params("cramped_room"))
