"""Style features: hand-counted tiny trajectories, human replay against the recorded score, rollout counters
against the simulator's own event log, and bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcook.agents.policy import RandomPolicy
from jaxcook.env import Action, EnvSpec, Obj, reset_state, transition
from jaxcook.styles.features import (
    COUNTERS,
    RAW_FEATURES,
    STYLE_FEATURES,
    C,
    StyleDataError,
    StyleNormalizer,
    StyleTable,
    human_style_counts,
    play_style_counts,
    raw_features,
    rollout_style_table,
    step_counts,
)

N, S, E, W, STAY, INT = (int(a) for a in Action)
# cramped_room:  y0 X X P X X  /  y1 O . . 2 O  /  y2 X 1 . . X  /  y3 X D X S X   (positions are (x, y))
PARAMS = EnvSpec("cramped_room").params()


@jax.jit
def _counts(s0, acts):
    def body(s, a):
        nxt, info = transition(s, a, PARAMS)
        return nxt, step_counts(s, a, info, PARAMS)

    _, per_step = jax.lax.scan(body, s0, acts)
    return per_step


MAX_STEPS = 8  # scripts are padded with STAY to one length (one compile); the padding steps are cut off


def run(s0, p0, p1):
    acts = np.full((MAX_STEPS, 2), STAY, np.int32)
    acts[: len(p0)] = np.stack([p0, p1], 1)
    per_step = np.asarray(_counts(s0, jnp.asarray(acts)))[: len(p0)]  # [T, 2, C]
    total = per_step.sum(0)
    feats = np.asarray(raw_features(total))
    counts = {n: total[:, i] for i, n in enumerate(COUNTERS)}
    return per_step, counts, {n: feats[:, i] for i, n in enumerate(RAW_FEATURES)}


def test_fetch_and_pot_hand_counted():
    s0 = reset_state(jax.random.PRNGKey(0), PARAMS)
    assert s0.pos.tolist() == [[1, 2], [3, 1]] and int(s0.dir[0]) == 0  # P0 faces north
    # P0: north to (1,1), turn west to the onion dispenser, take an onion, east to (2,1), face the pot, put it in
    per_step, c, f = run(s0, [N, W, INT, E, N, INT], [STAY] * 6)
    assert c["steps"].tolist() == [6, 6]
    assert c["button"].tolist() == [6, 0] and c["interact"].tolist() == [2, 0]
    assert c["grab_ingredient"].tolist() == [1, 0] and c["pot_ingredient"].tolist() == [1, 0]
    assert c["hold_ingredient"].tolist() == [3, 0]  # holding in the states before steps 4, 5, 6
    assert c["drop_ingredient"].tolist() == [0, 0]
    assert c["next_to_partner"].tolist() == [2, 2]  # (2,1) next to (3,1) before steps 5 and 6
    assert c["pot_empty"].tolist() == [6, 6]  # the onion lands after the last pre-step state
    assert c["cooking"].tolist() == [0, 0] and c["team_points"].tolist() == [0, 0]
    # the nearest station: from (1,2) facing N the dish dispenser below is turn + interact = 2; from (1,1)
    # facing W the onion dispenser is one INTERACT away
    assert per_step[0, 0, C["dist_to_object"]] == 2 and per_step[2, 0, C["dist_to_object"]] == 1
    assert f["activity"][0] == pytest.approx(1.0) and f["interactivity"][0] == pytest.approx(2 / 6)
    assert f["stress"][0] == pytest.approx(3.0) and f["activity"][1] == 0 and f["stress"][1] == 0
    assert f["grab_ingredient"][0] == pytest.approx(100 / 6)
    assert f["ingredient_in_pot"][0] == 1.0 and f["ingredient_hold_time"][0] == 3.0
    assert f["hold_ingredient"][0] == pytest.approx(0.5) and f["hold_object"][0] == pytest.approx(0.5)
    assert f["next_to_partner"].tolist() == pytest.approx([1 / 3, 1 / 3]) and f["empty_pot"][0] == 1.0


def _ready_soup_state():
    """P0 at (2,1) facing the pot with a dish, a ready 3-onion soup in the pot; P1 at (1,2) facing the dish
    dispenser (1,3), empty-handed."""
    s = reset_state(jax.random.PRNGKey(0), PARAMS)
    return s.replace(
        pos=jnp.array([[2, 1], [1, 2]], jnp.int32), dir=jnp.array([0, 1], jnp.int32),
        held=jnp.array([Obj.DISH, Obj.NONE], jnp.int32),
        obj=s.obj.at[0, 2].set(Obj.SOUP), soup_onions=s.soup_onions.at[0, 2].set(3),
        soup_tick=s.soup_tick.at[0, 2].set(20))


def test_plate_deliver_and_dish_handling_hand_counted():
    # P0: plate the soup, down to (2,2), east to (3,2), face the window, deliver, wait
    # P1: take a dish (the soup is ready), wait, face the counter (0,2), put the dish down, wait, take it back
    _, c, f = run(_ready_soup_state(), [INT, S, E, S, INT, STAY], [INT, STAY, W, INT, STAY, INT])
    assert c["grab_soup"].tolist() == [1, 0] and c["deliver"].tolist() == [1, 0]
    assert c["hand_in_points"].tolist() == [20, 0] and c["team_points"].tolist() == [20, 20]
    assert c["grab_dish"].tolist() == [0, 2] and c["drop_dish"].tolist() == [0, 1]
    assert c["dish_while_cooking"].tolist() == [0, 1]  # only the first dish: the pot is empty for the second
    assert c["hold_soup"].tolist() == [4, 0] and c["hold_dish"].tolist() == [1, 3]
    assert c["button"].tolist() == [5, 4] and c["interact"].tolist() == [2, 3]
    assert c["next_to_partner"].tolist() == [1, 1]  # (2,2) beside (1,2) before step 3
    assert c["pot_empty"].tolist() == [5, 5] and c["cooking"].tolist() == [0, 0]
    assert f["soup_delivery"].tolist() == [1.0, 0.0]
    assert f["put_down_efficiency"].tolist() == [1.0, 0.0]
    assert f["efficient_plate_grabbing"].tolist() == [0.0, 0.5]
    assert f["efficiency"].tolist() == pytest.approx([4.0, 5.0]) and f["stress"].tolist() == pytest.approx([2.5, 4 / 3])
    assert f["hand_in_points"][0] == pytest.approx(2000 / 6) and f["drop_soup"].tolist() == [0, 0]


def test_put_downs_on_counters_hand_counted():
    # P0 at (1,2) faces the counter (0,2) with an onion; P1 at (3,2) faces the counter (4,2) with a soup
    s = reset_state(jax.random.PRNGKey(0), PARAMS)
    s = s.replace(pos=jnp.array([[1, 2], [3, 2]], jnp.int32), dir=jnp.array([3, 2], jnp.int32),
                  held=jnp.array([Obj.ONION, Obj.SOUP], jnp.int32), held_soup=jnp.array([[0, 0], [3, 0]], jnp.int32))
    # both put down, both take back; then P1 turns to the window (3,3) and delivers
    _, c, f = run(s, [INT, INT, STAY, STAY], [INT, INT, S, INT])
    assert c["drop_ingredient"].tolist() == [1, 0] and c["grab_ingredient"].tolist() == [1, 0]
    assert c["drop_soup"].tolist() == [0, 1] and c["grab_soup"].tolist() == [0, 1] and c["deliver"].tolist() == [0, 1]
    assert c["hold_ingredient"].tolist() == [3, 0] and c["hold_soup"].tolist() == [0, 3]
    assert f["ingredient_in_pot"].tolist() == [0.0, 0.0] and f["ingredient_hold_time"][0] == 3.0
    assert f["soup_delivery"].tolist() == [0.0, 0.5] and f["put_down_efficiency"].tolist() == [0.0, 0.5]
    assert f["drop_ingredient"][0] == pytest.approx(25.0) and f["drop_soup"][1] == pytest.approx(25.0)


def test_cooking_counters_and_actions_while_cooking():
    s = _ready_soup_state()
    s = s.replace(soup_tick=s.soup_tick.at[0, 2].set(5), held=jnp.array([Obj.NONE, Obj.NONE], jnp.int32))
    _, c, f = run(s, [STAY, E, STAY, STAY], [STAY] * 4)  # cooking ticks 5..8 < 20: cooking every step
    assert c["cooking"].tolist() == [4, 4] and c["button_while_cooking"].tolist() == [1, 0]
    assert f["actions_while_cooking"].tolist() == [0.25, 0.0] and c["pot_empty"].tolist() == [0, 0]


def test_rollout_counters_agree_with_the_event_log():
    policy = RandomPolicy()
    final, counts = jax.jit(lambda k: play_style_counts(PARAMS, policy, (), policy, (), k, 8, 0, 120))(
        jax.random.PRNGKey(3))
    counts, ev = np.asarray(counts), np.asarray(final.event_counts)
    from jaxcook.env.types import Event

    assert counts.shape == (8, 2, len(COUNTERS))
    np.testing.assert_array_equal(counts[..., C["steps"]], 120)
    np.testing.assert_array_equal(counts[..., C["grab_ingredient"]],
                                  ev[..., Event.ONION_PICKUP] + ev[..., Event.TOMATO_PICKUP])
    np.testing.assert_array_equal(counts[..., C["pot_ingredient"]], ev[..., Event.POTTING_ONION])
    np.testing.assert_array_equal(counts[..., C["grab_dish"]], ev[..., Event.DISH_PICKUP])
    np.testing.assert_array_equal(counts[..., C["team_points"]][:, 0], np.asarray(final.sparse_return))
    assert counts[..., C["button"]].min() > 0  # random play presses buttons
    table = rollout_style_table("random", "cramped_room", final.sparse_return, counts)
    assert len(table) == 16 and np.isfinite(table.raw).all()
    with pytest.raises(StyleDataError, match="too short"):
        rollout_style_table("random", "cramped_room", final.sparse_return, counts, min_steps=200)


@pytest.fixture(scope="module")
def cramped_table(human_data):
    return human_style_counts(human_data["train"]["cramped_room"], source="human:train")


def test_human_replay_reproduces_the_recorded_score(human_data, cramped_table):
    trans = human_data["train"]["cramped_room"]
    table = cramped_table
    assert len(table) == 2 * len(trans.trial_ids)
    np.testing.assert_array_equal(table.counts[:, C["team_points"]], table.score)  # every soup accounted for
    per_trial = {t: (trans.trial == t).sum() for t in trans.trial_ids}
    np.testing.assert_array_equal(table.counts[:, C["steps"]], [per_trial[g] for g in table.game])
    # the two seats of a trial deliver the trial's soups between them
    both = table.counts[:, C["hand_in_points"]].reshape(-1, 2).sum(1)
    np.testing.assert_array_equal(both, table.score[::2])
    assert np.isfinite(table.raw).all()
    norm = StyleNormalizer.fit(table)
    x = norm.transform(table)
    assert x.shape == (len(table), len(STYLE_FEATURES))
    assert x[:, : len(RAW_FEATURES)].min() == 0.0 and x[:, : len(RAW_FEATURES)].max() <= 1.0
    again = StyleNormalizer.from_json(norm.to_json()).transform(table)
    np.testing.assert_array_equal(x, again)
    cols = StyleTable.from_columns(table.to_columns())
    np.testing.assert_allclose(cols.raw, table.raw, rtol=1e-6)
    short = trans.select(trans.trial == trans.trial_ids[0])
    short = short.select(np.arange(10))
    with pytest.raises(StyleDataError, match="trial .* has 10 steps, too short"):
        human_style_counts(short)
    with pytest.raises(StyleDataError, match="no normalisation for layout"):
        norm.transform(StyleTable.from_columns({**table.to_columns(), "layout": np.full(len(table), "ring")}))


def test_recordings_replayed_together_give_each_its_own_table(human_data, cramped_table):
    """Both splits of a layout are replayed in one call (``human_styles``): each recording's table equals its
    table alone, trial ids that repeat across recordings stay apart, and a recording of another layout is
    refused."""
    from jaxcook.styles.features import _style_counts

    trans = human_data["train"]["cramped_room"]
    ids = trans.trial_ids
    first, rest = trans.select(np.isin(trans.trial, ids[:3])), trans.select(~np.isin(trans.trial, ids[:3]))
    a, b, again = _style_counts([("a", first), ("b", rest), ("c", first)], "2019", 50)
    whole = {k: v for k, v in cramped_table.to_columns().items() if k != "source"}
    both = StyleTable.concat([a, b]).to_columns()
    for k, v in whole.items():
        np.testing.assert_array_equal(both[k], v, err_msg=k)
    np.testing.assert_array_equal(again.counts, a.counts)
    assert set(a.source) == {"a"} and set(b.source) == {"b"} and set(again.source) == {"c"}
    with pytest.raises(StyleDataError, match="several layouts"):
        _style_counts([("a", first), ("x", human_data["train"]["asymmetric_advantages"])], "2019", 50)


def test_style_clustering_pipeline_files_and_roundtrip(cramped_table, tmp_path):
    import json

    from jaxcook.styles.clusters import (
        SearchSettings,
        assign_clusters,
        cluster_styles,
        load_clustering,
        save_clustering,
    )

    table = cramped_table
    norm = StyleNormalizer.fit(table)
    settings = SearchSettings(threshold=0.6, sizes=(2, 3), pca_dims=(2,), ks=(2, 3), restarts=2, iters=30)
    res = cluster_styles(table, norm, settings, log=lambda m: None)
    assert len(res.kept) < len(res.candidates) and set(res.dropped) == set(res.candidates) - set(res.kept)
    # after pruning no two kept features correlate above the threshold
    off = np.abs(res.corr_after - np.eye(len(res.kept)))
    assert off.max() <= 0.6 + 1e-9
    for _name, (kept_as, r) in res.dropped.items():
        assert kept_as in res.kept and abs(r) > 0.6
    assert np.all(np.diff(res.search.db[np.isfinite(res.search.db)]) >= 0)  # sorted by Davies-Bouldin
    files = save_clustering(res, table, norm, tmp_path)
    doc = json.loads(files["json"].read_text())
    assert doc["chosen"]["db"] == pytest.approx(float(res.search.db[0]))
    assert {"clusters", "stars", "scores", "search", "correlation_before"} <= set(files)
    labels = load_clustering(tmp_path, table)
    np.testing.assert_array_equal(labels, res.search.labels[0])
    # the saved assignment rule puts every clustered player back in its own cluster (k-means is at a fixed point)
    again, dist = assign_clusters(tmp_path, table)
    np.testing.assert_array_equal(again, labels)
    assert np.all(dist >= 0)
    prof = doc["profiles"]["clusters"]
    assert sum(c["players"] for c in prof.values()) == len(table)
    with pytest.raises(StyleDataError, match="not in the clustering"):
        load_clustering(tmp_path, StyleTable.from_columns({**table.to_columns(), "game": table.game + 1000}))
    with pytest.raises(StyleDataError, match="cannot make 40 clusters"):
        cluster_styles(table, norm, SearchSettings(ks=(3, 40)), log=lambda m: None)
    with pytest.raises(StyleDataError, match="survive the pruning"):
        cluster_styles(table, norm, SearchSettings(threshold=0.6, sizes=(30,)), log=lambda m: None)


def test_normaliser_is_per_layout_min_max_and_forms_the_aggregates():
    rng = np.random.default_rng(0)
    counts = rng.integers(0, 50, size=(6, len(COUNTERS))).astype(np.float32)
    counts[:, C["steps"]] = 400
    cols = {"source": np.full(6, "human:train"), "layout": np.array(["a", "a", "a", "b", "b", "b"]),
            "game": np.arange(6), "seat": np.zeros(6, np.int8), "score": np.zeros(6, np.float32)}
    table = StyleTable.from_columns(cols | {f"count_{n}": counts[:, i] for i, n in enumerate(COUNTERS)})
    x = StyleNormalizer.fit(table).transform(table)
    for lay in ("a", "b"):  # each layout's own range maps to [0, 1]
        m = table.layout == lay
        raw = table.raw[m]
        span = raw.max(0) - raw.min(0)
        want = np.where(span > 0, (raw - raw.min(0)) / np.where(span > 0, span, 1), 0)
        np.testing.assert_allclose(x[m, : len(RAW_FEATURES)], want, rtol=1e-5, atol=1e-6)
    col = lambda name: x[:, STYLE_FEATURES.index(name)]
    np.testing.assert_allclose(col("multitasking"),
                               0.3 * col("actions_while_cooking") + 0.7 * col("plate_while_cooking"), rtol=1e-6)
    np.testing.assert_allclose(col("insecure"), col("next_to_partner") + col("hold_object"), rtol=1e-6)


def test_population_style_table_with_a_partner_keeps_the_agents_seat():
    from jaxcook.agents.networks import make_network
    from jaxcook.agents.policy import BCPolicy, NetworkPolicy
    from jaxcook.styles.features import population_style_table

    net = make_network("bc", hidden=(8,))
    members = jax.tree.map(lambda *x: jnp.stack(x),
                           *[net.init(jax.random.PRNGKey(i), jnp.zeros((1, 62))) for i in range(2)])
    partner = net.init(jax.random.PRNGKey(9), jnp.zeros((1, 62)))
    t = population_style_table(PARAMS, "cramped_room", NetworkPolicy(net, "featurized62"), members, ["a", "b"],
                               jax.random.PRNGKey(0), 4, 60, BCPolicy(net, obs="featurized62"), partner)
    assert len(t) == 2 * 4 and t.source.tolist() == ["a"] * 4 + ["b"] * 4
    assert t.seat.tolist() == [0, 0, 1, 1] * 2  # half the games in each seat, the member's own row
    np.testing.assert_array_equal(t.counts[:, C["steps"]], 60)
    self_play = population_style_table(PARAMS, "cramped_room", NetworkPolicy(net, "featurized62"), members,
                                       ["a", "b"], jax.random.PRNGKey(0), 3, 60)
    assert len(self_play) == 2 * 3 * 2  # both seats of every game
    with pytest.raises(StyleDataError, match="3 names for 2"):
        population_style_table(PARAMS, "cramped_room", NetworkPolicy(net, "featurized62"), members, ["a", "b", "c"],
                               jax.random.PRNGKey(0), 3, 60)
