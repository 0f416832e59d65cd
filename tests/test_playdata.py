"""Play data: per-player study features from the simulator's event counters, for a population's self-play."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.policy import ScriptedPolicy
from jaxcook.archetypes.playdata import STUDY_FEATURES, play_table, study_features
from jaxcook.env import EnvSpec
from jaxcook.env.types import EVENT_TYPES, Event
from jaxcook.io.tables import load_table, save_table


def test_study_features_are_the_named_event_sums():
    counts = np.zeros((2, len(EVENT_TYPES)), np.float32)
    counts[0, Event.ONION_DROP] = 2
    counts[0, Event.DISH_DROP] = 1
    counts[0, Event.SOUP_DROP] = 1
    counts[0, Event.POTTING_ONION] = 6
    counts[1, Event.SOUP_PICKUP] = 2
    counts[1, Event.SOUP_DELIVERY] = 2
    counts[1, Event.USEFUL_ONION_DROP] = 5  # a refinement of onion_drop, not counted twice
    np.testing.assert_array_equal(study_features(counts), [[4, 6, 0, 0], [0, 0, 2, 2]])


def test_play_table_rows_and_event_consistency(tmp_path):
    # a "population" of two scripted cooks (params-free policy: stacked dummy params)
    params = EnvSpec("cramped_room", cook_time=5).params()
    table = play_table(params, ScriptedPolicy(epsilon=0.05), jnp.zeros((2, 1)), ["cook_a", "cook_b"],
                       jax.random.PRNGKey(0), games=(3, 5), horizon=200)
    n = len(table["score"])
    per_member = [int((table["member"] == i).sum()) // 2 for i in (0, 1)]
    assert all(3 <= g <= 5 for g in per_member) and n == 2 * sum(per_member)
    # features are the event sums; the two players of a game share one score; deliveries x 20 = score
    for f, events in (("onions_boiled", ["potting_onion"]), ("soups_delivered", ["soup_delivery"]),
                      ("objects_placed", ["onion_drop", "tomato_drop", "dish_drop", "soup_drop"])):
        np.testing.assert_array_equal(table[f], sum(table[f"event_{e}"] for e in events))
    for i in (0, 1):
        rows = table["member"] == i
        s0 = table["score"][rows & (table["seat"] == 0)]
        s1 = table["score"][rows & (table["seat"] == 1)]
        np.testing.assert_array_equal(s0, s1)
        delivered = (table["soups_delivered"][rows & (table["seat"] == 0)]
                     + table["soups_delivered"][rows & (table["seat"] == 1)])
        np.testing.assert_array_equal(s0, 20 * delivered)
    assert table["soups_delivered"].sum() > 0  # the scripted cooks do cook
    files = save_table(table, tmp_path / "pd", {"features": list(STUDY_FEATURES), "layout": "cramped_room"})
    back, meta = load_table(tmp_path / "pd")
    assert meta["rows"] == n and meta["features"] == list(STUDY_FEATURES)
    np.testing.assert_array_equal(back["soups_plated"], table["soups_plated"])
    assert files["csv"].read_text().count("\n") == n + 1
