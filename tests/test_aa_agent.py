"""The AA agent: partner features from the event log, exact alignment, and the four model-choice rules."""

import dataclasses

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcook.agents.policy import ScriptedPolicy
from jaxcook.archetypes.agent import AAAgent
from jaxcook.archetypes.coop import closest_members, make_aa_agent
from jaxcook.archetypes.playdata import study_features
from jaxcook.env import EnvSpec, Overcooked

ARCHETYPES = np.array([[20.0, 2.0, 0.0, 0.0], [0.0, 30.0, 0.0, 0.0], [1.0, 0.0, 10.0, 10.0]])


class _OneActionNet:
    """Model k always takes action k (its params are the logits)."""

    def apply(self, params, obs):
        logits = jnp.broadcast_to(params, obs.shape[:-1] + params.shape[-1:])
        return distrax.Categorical(logits=logits), jnp.zeros(obs.shape[:-1])


def _models(k=3):
    return [jnp.asarray(np.where(np.arange(6) == i, 30.0, 0.0), jnp.float32) for i in range(k)]


def _game(agent, params, steps=120, seed=0):
    """AA agent in seat 0, the scripted cook in seat 1, step by step; returns per-step records."""
    env = Overcooked(obs="featurized96", obs_dtype=jnp.float32)
    env_params = EnvSpec("cramped_room", cook_time=5).params()
    partner = ScriptedPolicy(epsilon=0.0)
    _, state = env.reset(jax.random.PRNGKey(seed), env_params)
    carry = agent.init_carry(1)
    seat0, seat1 = jnp.zeros((1,), jnp.int32), jnp.ones((1,), jnp.int32)

    @jax.jit
    def step(state, carry, key):
        k1, k2 = jax.random.split(key)
        b = jax.tree.map(lambda x: x[None], state)
        obs = env.observe(state, env_params)[None]
        a0, carry = agent.act(params, obs[:, 0], b, seat0, carry, k1, env_params)
        a1, _ = partner.act((), None, b, seat1, (), k2, env_params)
        nxt, info = env.step_env(state, jnp.stack([a0[0], a1[0]]), env_params)
        return nxt, carry, a0[0], info.events[1]

    records, events = [], np.zeros(25, np.int64)
    for t in range(steps):
        before = events.copy()
        state, carry, a, ev = step(state, carry, jax.random.PRNGKey(1000 * seed + t))
        events += np.asarray(ev)
        records.append((int(a), np.asarray(carry.features[0]), before, np.asarray(carry.weights[0]),
                        int(carry.switches[0])))
    return records


def test_partner_features_follow_the_simulators_events_and_weights_are_exact():
    agent, params = make_aa_agent(_OneActionNet(), "featurized96", _models(), ARCHETYPES, rule="sample")
    records = _game(agent, params)
    for _action, feats, before, w, _ in records:
        # at each decision the agent has seen exactly the partner's events of the steps so far
        np.testing.assert_array_equal(feats, study_features(before.astype(np.float32)))
        assert w.min() >= 0 and abs(w.sum() - 1) < 1e-5
    assert records[-1][1][1] > 0  # the scripted partner potted onions: the features moved
    t = len(records) - 1
    from jaxcook.solvers.archetypal import align

    expect = align((records[-1][1] * 400 / t)[None], ARCHETYPES)[0]
    np.testing.assert_allclose(records[-1][3], expect, atol=1e-4)


def test_rules_choose_models_by_the_weights():
    models = _models()
    runs = {}
    for rule in ("sample", "ema", "hysteresis", "mix"):
        agent, params = make_aa_agent(_OneActionNet(), "featurized96", models, ARCHETYPES, rule=rule, margin=0.3)
        runs[rule] = _game(agent, params, steps=150, seed=1)
    # the acting model is the action taken (model k takes action k); with weights w it is drawn ~ w
    for rule in ("sample", "hysteresis"):
        acts = [a for a, *_ in runs[rule]]
        assert set(acts) <= {0, 1, 2}
    sample_switches = runs["sample"][-1][4]
    hyst_switches = runs["hysteresis"][-1][4]
    assert hyst_switches < sample_switches  # hysteresis cures the indecision
    ema_w = np.stack([r[3] for r in runs["ema"]])
    raw_w = np.stack([r[3] for r in runs["sample"]])
    assert np.abs(np.diff(ema_w, axis=0)).mean() < np.abs(np.diff(raw_w, axis=0)).mean()
    with pytest.raises(ValueError, match="unknown AA rule"):
        AAAgent(network=_OneActionNet(), obs="featurized96", num_models=3, rule="vote")
    with pytest.raises(ValueError, match="2 cooperative models for 3 archetypes"):
        make_aa_agent(_OneActionNet(), "featurized96", models[:2], ARCHETYPES)


def test_closest_members_pick_the_nearest_mean_profile():
    rng = np.random.default_rng(0)
    table = {"member": np.repeat(np.arange(4), 50)}
    centres = np.array([[19, 2, 0, 0], [0, 28, 1, 1], [1, 1, 9, 9], [5, 10, 5, 5]], float)
    x = centres[table["member"]] + rng.normal(0, 0.5, (200, 4))
    for j, f in enumerate(("a", "b", "c", "d")):
        table[f] = x[:, j]
    member, dist = closest_members(table, ("a", "b", "c", "d"), ARCHETYPES)
    assert member.tolist() == [0, 1, 2] and dist.shape == (3, 4)


def test_study_tables_measures_and_tests(tmp_path):
    from jaxcook.agents.policy import RandomPolicy
    from jaxcook.evaluation.aa_study import format_table, run_study, save_study

    env_params = EnvSpec("cramped_room", cook_time=3).params()
    aa, aa_params = make_aa_agent(_OneActionNet(), "featurized96", _models(), ARCHETYPES, rule="hysteresis")
    agents = {"AA": (aa, jax.tree.map(lambda x: x[None], aa_params)),
              "scripted": (ScriptedPolicy(epsilon=0.05), jnp.zeros((2, 1))), "random": (RandomPolicy(), ())}
    groups = {"cooks": (ScriptedPolicy(epsilon=0.1), jnp.zeros((3, 1)))}
    res = run_study(env_params, agents, groups, jax.random.PRNGKey(0), games=2, horizon=120, log=lambda s: None)
    t = res["table"]
    assert t["scripted"]["cooks"]["games"] == 2 * 3 * 2 * 2 and t["random"]["cooks"]["games"] == 1 * 3 * 2 * 2
    for row in t.values():
        assert np.isfinite([row["cooks"][k] for k in ("mean", "sd", "se")]).all()
    assert t["scripted"]["cooks"]["mean"] > 0 and t["random"]["cooks"]["mean"] > 0  # the partner cooks do cook
    assert t["random"]["cooks"]["idle_a"] > 0
    assert "switches" in t["AA"]["cooks"] and "switches" not in t["random"]["cooks"]
    assert set(res["tests"]) == {"AA vs scripted", "AA vs random", "scripted vs random"}
    assert 0 <= res["tests"]["scripted vs random"]["p"] <= 1
    files = save_study(res, tmp_path)
    assert "paired Wilcoxon" in files["table"].read_text() and files["png"].stat().st_size > 5000
    assert "CoV" in format_table(res)


def test_study_plays_entries_of_one_policy_together_as_each_pair_alone():
    """run_study's blocks (one compiled program for entries of one policy): every (agent, group) pair gets the
    scores it gets alone with the same key."""
    import itertools

    from jaxcook.agents.policy import RandomPolicy
    from jaxcook.evaluation.aa_study import pair_games, run_study

    env_params = EnvSpec("cramped_room", cook_time=3).params()
    # the policies, horizon and shapes of test_study_tables_measures_and_tests where they can be (its compiled
    # programs serve); the scripted cooks' random moves use the key: a key given to the wrong pair shows
    cook, partner = ScriptedPolicy(epsilon=0.05), ScriptedPolicy(epsilon=0.1)
    agents = {"a": (cook, jnp.zeros((2, 1))), "b": (cook, jnp.ones((1, 1))), "r": (RandomPolicy(), ())}
    groups = {"g1": (partner, jnp.zeros((3, 1))), "g2": (partner, jnp.zeros((1, 1)))}
    logs = []
    res = run_study(env_params, agents, groups, jax.random.PRNGKey(1), games=2, horizon=120, log=logs.append)
    assert len(logs) == 2 and "a, b with g1, g2 (3 x 4 x 2 seats" in logs[0]  # 2 programs, not 6
    key, keys = jax.random.PRNGKey(1), {}
    for an, gn in itertools.product(agents, groups):
        key, keys[an, gn] = jax.random.split(key)
    for an, gn in (("b", "g2"), ("a", "g1"), ("r", "g1")):  # off the blocks' first row and column, and on them
        alone = pair_games(env_params, *agents[an], *groups[gn], keys[an, gn], games=2, horizon=120)
        assert res["cells"][an][gn] == alone["score"].mean(axis=(0, 3)).ravel().tolist(), (an, gn)
    assert res["table"]["a"]["g1"]["games"] == 2 * 3 * 2 * 2 and res["table"]["b"]["g2"]["games"] == 1 * 1 * 2 * 2


def test_partner_weights_play_groups_of_one_policy_together_as_each_group_alone():
    """The oracle's weights (partner_weights): groups of one policy play in one program, each group's partners
    with the keys they get alone, so every group's weights equal those of a call with that group only."""
    from jaxcook.agents.policy import RandomPolicy
    from jaxcook.evaluation.aa_study import partner_weights

    env_params = EnvSpec("cramped_room", cook_time=3).params()
    # single-member groups: the calls alone share one program per policy (what the test pays is compiles); the
    # STAY-heavy partner's weights differ from the others'
    stay, move = [0.0, 0, 0, 0, 3.0, 0], [1.0, 1, 1, 1, 0, 1]
    groups = {"g1": (_Biased(), jnp.asarray([move])), "r": (RandomPolicy(), ()),
              "g2": (_Biased(), jnp.asarray([stay]))}
    archetypes = np.asarray([[0.1, 0.2, 0.3, 0.4], [0.9, 0.1, 0.5, 0.2], [0.3, 0.8, 0.1, 0.6]])
    run = lambda g, key: partner_weights(env_params, _Biased(), jnp.zeros((6,)), g, archetypes, key, games=2,
                                         horizon=60, stays=[5.0, 30.0, 55.0])
    together = run(groups, jax.random.PRNGKey(3))
    assert list(together) == ["g1", "r", "g2"]
    key = jax.random.PRNGKey(3)
    for name, group in groups.items():
        alone = run({name: group}, key)
        np.testing.assert_array_equal(together[name], alone[name], err_msg=name)
        assert together[name].shape == (1, 3)
        np.testing.assert_allclose(together[name].sum(axis=1), 1.0, rtol=1e-6)
        key, _ = jax.random.split(key)
    assert not np.allclose(together["g2"][0], together["g1"][0])


@dataclasses.dataclass(frozen=True)
class _Biased:
    """Samples each step from softmax(params): both a member's params and its key show in its games."""

    obs: None = None

    def init_carry(self, batch):
        return ()

    def act(self, params, obs, state, seat, carry, key, env_params):
        logits = jnp.broadcast_to(params, (seat.shape[0], params.shape[-1]))
        return jax.random.categorical(key, logits).astype(jnp.int32), carry

    def reset(self, carry, done):
        return carry


def test_over_pairs_gives_each_pair_and_seating_the_games_it_gets_alone():
    """The flattened (agent, partner, seat) batch of ``over_pairs`` and the one-scan ``play_both_seats``: each
    triple's final states equal a plain game with that member pair, seating and half of the pair's key."""
    from jaxcook.agents.play import over_pairs, play, play_both_seats

    env_params = EnvSpec("cramped_room", cook_time=3).params()
    pol = _Biased()
    pa = jnp.asarray(np.random.default_rng(0).normal(0, 2, (2, 6)), jnp.float32)
    pb = jnp.asarray(np.random.default_rng(1).normal(0, 2, (3, 6)), jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(4), 6).reshape(2, 3, -1)

    def one(x, y, seat, k):
        final = play(env_params, pol, x, pol, y, k, 2, seat, horizon=40)
        return {"pos": final.pos, "events": final.event_counts, "score": final.sparse_return}

    out = jax.jit(lambda a, b, k: over_pairs(one, a, b, k))(pa, pb, keys)
    assert out["pos"].shape == (2, 3, 2, 2, 2, 2)  # [A, P, seat, games, players, xy]
    alone = jax.jit(one)
    for i, j in ((0, 2), (1, 0), (1, 1)):
        halves = jax.random.split(keys[i, j])
        for s in (0, 1):
            ref = alone(pa[i], pb[j], jnp.int32(s), halves[s])
            for name, v in ref.items():
                np.testing.assert_array_equal(out[name][i, j, s], v, err_msg=f"{name} of pair {(i, j)} seat {s}")
    assert len({out["pos"][i, j, s].tobytes() for i in range(2) for j in range(3) for s in range(2)}) == 12
    both = jax.jit(lambda k: play_both_seats(env_params, pol, pa[1], pol, pb[2], k, 2, horizon=40))(keys[1, 2])
    np.testing.assert_array_equal(both, out["score"][1, 2])


def test_deal_slots_gives_each_index_its_rounded_share():
    from jaxcook.archetypes.coop import deal_slots

    assert deal_slots([0.5, 0.25, 0.25], 4).tolist() == [0, 0, 1, 2]
    d = deal_slots([0.1, 0.6, 0.3], 40)
    assert np.bincount(d).tolist() == [4, 24, 12] and d.tolist() == sorted(d.tolist())
    assert np.bincount(deal_slots([1, 1, 1], 10), minlength=3).sum() == 10  # largest remainders fill up
    with pytest.raises(ValueError, match="nonnegative"):
        deal_slots([0.5, -0.1], 4)


def test_neighbourhoods_weigh_members_by_their_seat_and_keep_a_uniform_share():
    from jaxcook.archetypes.coop import member_weights, neighbourhood

    # member 0 plays archetype 0 in seat 0 and archetype 1 in seat 1; member 1 plays archetype 2 in both seats
    table = {"member": np.array([0, 0, 0, 0, 1, 1]), "seat": np.array([0, 1, 0, 1, 0, 1])}
    rows = ARCHETYPES[[0, 1, 0, 1, 2, 2]]
    for j, f in enumerate(("a", "b", "c", "d")):
        table[f] = rows[:, j]
    w = member_weights(table, ("a", "b", "c", "d"), ARCHETYPES)
    assert w.shape == (3, 2, 2)
    np.testing.assert_allclose(w[:, 0, 0], [1, 0, 0], atol=1e-4)
    np.testing.assert_allclose(w[:, 0, 1], [0, 1, 0], atol=1e-4)
    np.testing.assert_allclose(w[:, 1, :], [[0, 0], [0, 0], [1, 1]], atol=1e-4)
    pools = neighbourhood(w, sharpen=2.0, generalist_share=0.2)  # [K, M, 3]: seat 0, seat 1, drawn
    np.testing.assert_allclose(pools.sum((1, 2)), 1.0)
    np.testing.assert_allclose(pools[0, 0], [0.8, 0.0, 0.1], atol=1e-4)  # archetype 0: member 0 in seat 0
    np.testing.assert_allclose(pools[2, 1], [0.4, 0.4, 0.1], atol=1e-4)  # archetype 2: member 1 in either seat
    with pytest.raises(ValueError, match="generalist_share"):
        neighbourhood(w, generalist_share=1.5)


def test_partner_pools_place_members_in_their_seats_and_bc_in_its_share():
    from jaxcook.agents.networks import make_network
    from jaxcook.agents.policy import NetworkPolicy, PoolPolicy
    from jaxcook.archetypes.coop import _pool

    net = make_network("mlp", hidden=(8,))
    pop = jax.tree.map(lambda *x: jnp.stack(x), *[net.init(jax.random.PRNGKey(i), jnp.zeros((1, 96))) for i in
                                                   range(2)])
    probs = np.array([[0.5, 0.0, 0.0], [0.0, 0.25, 0.25]])  # member 0 in seat 0; member 1 in seat 1 or drawn
    spec, params, desc = _pool(net, "featurized96", pop, None, probs, 0.0, 8)
    assert isinstance(spec.policy, NetworkPolicy) and spec.seated
    assert np.asarray(params.seats).tolist() == [0, 0, 0, 0, 1, 1, -1, -1]
    assert desc == {"slots": 8, "members": [4, 4], "bc": 0, "fixed_seats": 6}
    np.testing.assert_array_equal(params.params["params"]["Dense_0"]["kernel"][4],
                                  pop["params"]["Dense_0"]["kernel"][1])
    bc_net = make_network("bc", hidden=(8,))
    bc = (bc_net, bc_net.init(jax.random.PRNGKey(9), jnp.zeros((1, 62))), "featurized62")
    spec, params, desc = _pool(net, "featurized96", pop, bc, probs, 0.25, 8)
    assert isinstance(spec.policy, PoolPolicy) and desc["bc"] == 2
    assert np.asarray(params.seats)[-2:].tolist() == [-1, -1]
    assert np.bincount(np.asarray(params.params.which)).tolist() == [6, 2]  # 6 population slots, 2 BC slots


def test_sharpening_raises_the_weights_for_mix_by_default_and_leaves_the_papers_rule_raw():
    from jaxcook.archetypes.agent import RULE_SHARPEN

    env = Overcooked(obs="featurized96")
    env_params = EnvSpec("cramped_room").params()
    _, state = env.reset(jax.random.PRNGKey(0), env_params)
    counts = np.zeros((2, 25), np.int32)
    counts[1, 9] = 6  # the partner (seat 1) potted 6 onions, placed 2 and served 1 by step 100
    counts[1, 7], counts[1, 15] = 2, 1
    state = state.replace(event_counts=jnp.asarray(counts), time=jnp.int32(100))
    batch = jax.tree.map(lambda x: x[None], state)
    seat = jnp.zeros((1,), jnp.int32)
    raw = {}
    for rule, sharpen, trust in (("sample", None, 0), ("mix", None, 0), ("mix", 1.0, 0), ("mix", 3.0, 0),
                                 ("mix", 1.0, 300)):
        agent, params = make_aa_agent(_OneActionNet(), "featurized96", _models(), ARCHETYPES, rule=rule,
                                      sharpen=sharpen, trust=trust)
        raw[rule, sharpen if not trust else trust] = np.asarray(agent.alignment(params, batch, seat)[1][0], np.float64)
    w = raw["sample", None]
    assert w.max() < 0.95 and (w > 0.01).sum() >= 2  # a mixed partner
    np.testing.assert_allclose(raw["mix", 1.0], w, atol=1e-6)
    assert RULE_SHARPEN["mix"] == 4.0
    np.testing.assert_allclose(raw["mix", None], w ** 4 / (w ** 4).sum(), atol=1e-5)
    np.testing.assert_allclose(raw["mix", 3.0], w ** 3 / (w ** 3).sum(), atol=1e-5)
    # leaning on the generalist (the last model) while the weights are young: at step 100 with trust 300, 1/4 theirs
    np.testing.assert_allclose(raw["mix", 300], 0.25 * w + 0.75 * np.eye(3)[2], atol=1e-5)
    with pytest.raises(ValueError, match="generalist one of the 3 models"):
        AAAgent(network=_OneActionNet(), obs="featurized96", num_models=3, generalist=3)
    with pytest.raises(ValueError, match="sharpen must be > 0"):
        AAAgent(network=_OneActionNet(), obs="featurized96", num_models=3, sharpen=0.0)


def test_diagnosis_scores_each_model_the_oracle_and_the_rules_choice():
    from jaxcook.evaluation.aa_study import diagnose, format_diagnosis

    models = ["model: a", "model: b"]
    # two partners x two seats; model a is better with partner 0, b with partner 1
    res = {"groups": ["g"], "cells": {"model: a": {"g": [10, 12, 4, 6]}, "model: b": {"g": [6, 8, 20, 22]},
                                      "AA (mix)": {"g": [11, 11, 19, 19]}},
           "table": {"AA (mix)": {"g": {"usage": [[0.9, 0.1], [0.3, 0.7]]}}}}
    weights = {"g": np.array([[0.8, 0.2], [0.4, 0.6]]), "absent": np.ones((1, 2))}
    d = diagnose(res, weights, models, ["AA (mix)"])
    assert set(d) == {"g"}
    row = d["g"]
    assert row["alone"] == {"model: a": 8.0, "model: b": 14.0} and row["best_alone"] == "model: b"
    assert row["oracle"] == pytest.approx((10 + 12 + 20 + 22) / 4) and row["oracle_models"] == [1, 1]
    assert row["aa"]["AA (mix)"]["score"] == 15.0
    assert row["aa"]["AA (mix)"]["with_oracle_model"] == pytest.approx((0.9 + 0.7) / 2)
    text = format_diagnosis(d, models)
    assert "| g | 8.0 | **14.0** | 16.0 (1, 1) | (mix) 15.0 (80%) |" in text


def test_the_stay_feature_counts_the_partners_stays_in_the_game_loop_and_finds_human_like_partners():
    from jaxcook.agents.play import play_with_stats
    from jaxcook.agents.policy import NetworkPolicy, observe_step

    human = np.array([[0.5, 5.0, 0.5, 0.5]])
    agent, params = make_aa_agent(_OneActionNet(), "featurized96", _models(4), np.concatenate([ARCHETYPES, human]),
                                  stays=[20.0, 20.0, 20.0, 200.0])
    assert params.projector.archetypes.shape == (4, 5)
    # by hand: the partner is the other seat's player
    carry = agent.init_carry(2)
    joint = jnp.array([[0, 4], [4, 4]], jnp.int32)
    assert observe_step(agent, carry, joint, jnp.array([0, 1])).stays.tolist() == [1, 1]
    moved = jnp.array([[4, 0], [0, 4]], jnp.int32)
    assert observe_step(agent, carry, moved, jnp.array([0, 1])).stays.tolist() == [0, 0]
    assert observe_step(NetworkPolicy(_OneActionNet(), "featurized96"), (), joint, jnp.array([0, 1])) == ()
    # in the game loop: a partner that always stands still is counted every step and placed on the human archetype;
    # one that always moves is not
    env_params = EnvSpec("cramped_room", cook_time=3).params()
    partner = NetworkPolicy(_OneActionNet(), "featurized96")
    pp = jnp.asarray(np.where(np.arange(6)[None] == np.array([[4], [0]]), 30.0, 0.0), jnp.float32)  # STAY; UP
    carry = jax.jit(jax.vmap(lambda p: play_with_stats(env_params, agent, params, partner, p, jax.random.PRNGKey(0),
                                                       3, 1, 60)[2]))(pp)
    assert carry.stays.tolist() == [[60] * 3, [0] * 3]
    assert float(carry.weights[0, :, 3].min()) > 0.99 and float(carry.weights[1, :, 3].max()) < 0.01
    with pytest.raises(ValueError, match="pass stays"):
        agent.alignment(params, jax.tree.map(lambda x: x[None], Overcooked().reset(
            jax.random.PRNGKey(0), env_params)[1]), jnp.zeros((1,), jnp.int32))
    with pytest.raises(ValueError, match="stays must be 4 nonnegative counts"):
        make_aa_agent(_OneActionNet(), "featurized96", _models(4), np.concatenate([ARCHETYPES, human]), stays=[1, 2])
