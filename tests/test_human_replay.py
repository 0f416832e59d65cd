"""Replaying every recorded transition of the 2019 human trials through jaxcook's dynamics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import human_data_path
from jaxcook.env import make_params, transition
from jaxcook.env.interop import state_from_arrays
from jaxcook.human.data import HumanDataError, load_transitions, parse_joint_action

FIELDS = ("pos", "dir", "held", "held_soup", "obj", "soup_onions", "soup_tomatoes", "soup_tick")


@pytest.fixture(scope="module")
def human_transitions():
    return {split: load_transitions(human_data_path(split)) for split in ("train", "test")}


def _mismatches(tr, rules):
    params = make_params(tr.layout, rules)
    step = jax.jit(jax.vmap(transition, in_axes=(0, 0, None)))
    nxt, info = step(state_from_arrays(tr.states), jnp.asarray(tr.actions), params)
    bad = np.zeros(len(tr.actions), bool)
    for key in FIELDS:
        got = np.asarray(getattr(nxt, key))
        bad |= (got != tr.next_states[key]).reshape(len(bad), -1).any(axis=1)
    bad |= np.asarray(info.sparse_by_player).sum(axis=1) != tr.rewards
    return bad


def test_all_91102_transitions_replay_exactly_under_2019_rules(human_transitions):
    rows, mismatches = 0, 0
    for split, by_layout in human_transitions.items():
        assert set(by_layout) == {"cramped_room", "asymmetric_advantages", "coordination_ring",
                                  "forced_coordination", "counter_circuit"}
        for tr in by_layout.values():
            bad = _mismatches(tr, "2019")
            rows += len(bad)
            mismatches += int(bad.sum())
            assert not bad.any(), f"{split}/{tr.layout}: first mismatch at file row {tr.row[np.argmax(bad)]}"
    assert rows == 91102
    assert mismatches == 0


def test_interact_rules_differ_on_1528_rows(human_transitions):
    total = sum(int(_mismatches(tr, "interact").sum()) for by in human_transitions.values() for tr in by.values())
    assert total == 1528


def test_joint_action_parsing():
    assert parse_joint_action("[[-1, 0], 'INTERACT']").tolist() == [3, 5]
    assert parse_joint_action("[[0, 0], [0, 1]]").tolist() == [4, 1]
    with pytest.raises(ValueError, match="unknown move"):
        parse_joint_action("[[2, 0], [0, 1]]")
    with pytest.raises(ValueError, match="unknown action 'JUMP'"):
        parse_joint_action("[[0, 0], 'JUMP']")


def test_malformed_row_names_trial_and_row(tmp_path):
    import pandas as pd

    df = pd.read_pickle(human_data_path("test")).iloc[:50].copy()
    bad_index = df.index[7]
    df.loc[bad_index, "state"] = "{'players': [{'position': [0, 0], 'orientation': [0, -1]}], 'objects': {}}"
    path = tmp_path / "broken.pickle"
    df.to_pickle(path)
    with pytest.raises(HumanDataError, match=rf"trial \(.*worker .*\), row {bad_index}: bad state"):
        load_transitions(path)
