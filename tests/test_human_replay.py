"""Replaying every recorded transition of the 2019 human trials through jaxcook's dynamics."""

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import human_data_path, vtransition

from jaxcook.env import make_params
from jaxcook.env.interop import state_from_arrays
from jaxcook.human.data import HumanDataError, load_human_data, load_transitions, parse_joint_action

FIELDS = ("pos", "dir", "held", "held_soup", "obj", "soup_onions", "soup_tomatoes", "soup_tick")


@pytest.fixture(scope="module")
def human_transitions(human_data):
    return {split: data.layouts for split, data in human_data.items()}


@pytest.fixture(scope="module")
def mismatches(human_padded):
    """{rules: {layout: bool [rows]}}: the rows whose next state (every field, the whole padded grid included) or
    reward differs from the recording; both rule sets, every layout, through one compiled step."""
    out = {"2019": {}, "interact": {}}
    for layout, tr in human_padded.items():
        states, actions = state_from_arrays(tr.states), jnp.asarray(tr.actions)
        for rules, by_layout in out.items():
            nxt, info = vtransition(states, actions, make_params(tr.layout, rules))
            bad = np.zeros(tr.n, bool)
            for key in FIELDS:
                got = np.asarray(getattr(nxt, key))[: tr.n]
                bad |= (got != tr.next_states[key][: tr.n]).reshape(tr.n, -1).any(axis=1)
            bad |= np.asarray(info.sparse_by_player)[: tr.n].sum(axis=1) != tr.rewards[: tr.n]
            by_layout[layout] = bad
    return out


def test_all_91102_transitions_replay_exactly_under_2019_rules(human_transitions, human_padded, mismatches):
    for by_layout in human_transitions.values():
        assert set(by_layout) == {"cramped_room", "asymmetric_advantages", "coordination_ring",
                                  "forced_coordination", "counter_circuit"}
    rows, total = 0, 0
    for layout, bad in mismatches["2019"].items():
        tr = human_padded[layout]
        rows += len(bad)
        total += int(bad.sum())
        first = int(np.argmax(bad))
        assert not bad.any(), f"{tr.split[first]}/{layout}: first mismatch at file row {tr.row[first]}"
    assert rows == 91102 == sum(len(tr.actions) for by in human_transitions.values() for tr in by.values())
    assert total == 0


def test_interact_rules_differ_on_1528_rows(mismatches):
    assert sum(int(bad.sum()) for bad in mismatches["interact"].values()) == 1528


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
    with pytest.raises(HumanDataError, match=rf"trial \(.*worker .*\), step \d+ \(row {bad_index}\): bad state"):
        load_transitions(path)


def _one_trial_frame():
    import pandas as pd

    df = pd.read_pickle(human_data_path("test"))
    first = df[(df.layout_name == df.layout_name.iloc[0]) & (df.workerid_num == df.workerid_num.iloc[0])]
    return first.iloc[:40].copy()


@pytest.mark.parametrize("column, value, message", [
    ("joint_action", "[[0, 0], 'JUMP']", "bad joint_action"),
    ("reward", float("nan"), "reward is not finite"),
    ("cur_gameloop", -3.0, "cur_gameloop must be a non-negative integer"),
    ("layout", "['XXX', 'X1X', 'X2X', 'XXX']", "is not layout"),
])
def test_bad_rows_name_the_problem(tmp_path, column, value, message):
    df = _one_trial_frame()
    df[column] = df[column].astype(object)
    df.loc[df.index[5] if column != "layout" else df.index[0], column] = value
    path = tmp_path / "broken.pickle"
    df.to_pickle(path)
    with pytest.raises(HumanDataError, match=message):
        load_transitions(path)


def test_unknown_layout_name_and_missing_column(tmp_path):
    df = _one_trial_frame()
    df["layout_name"] = "kitchen_nightmare"
    df.to_pickle(tmp_path / "renamed.pickle")
    with pytest.raises(HumanDataError, match="unknown layout name 'kitchen_nightmare'"):
        load_transitions(tmp_path / "renamed.pickle")
    df.drop(columns=["joint_action"]).to_pickle(tmp_path / "cut.pickle")
    with pytest.raises(HumanDataError, match=r"missing column\(s\) \['joint_action'\]"):
        load_transitions(tmp_path / "cut.pickle")


def test_split_counts_order_and_trial_slices(human_data):
    train, test = human_data["train"], human_data["test"]
    assert (train.num_trials, test.num_trials) == (39, 37)
    assert train.num_rows + test.num_rows == 91102
    for data in (train, test):
        assert data.report["skipped"] == {} and data.report["rows"] == data.num_rows
        for tr in data:
            for tid, sl in tr.trial_slices().items():
                assert (tr.trial[sl] == tid).all()
                assert (np.diff(tr.step[sl]) > 0).all()  # sorted by step within a trial
                # consecutive rows chain: the next row starts where this one ended
                nxt = {k: v[sl] for k, v in tr.next_states.items()}
                cur = {k: v[sl] for k, v in tr.states.items()}
                chained = np.all(nxt["pos"][:-1] == cur["pos"][1:], axis=(1, 2))
                assert chained.mean() > 0.99
    # both naming schemes reach the same layout; counter_circuit trials start at (6,3) and (1,3)
    assert train["random3"] is train["counter_circuit"]
    cc = train["counter_circuit"]
    first_rows = [sl.start for sl in cc.trial_slices().values()]
    assert (cc.states["pos"][first_rows] == np.array([[6, 3], [1, 3]])).all()


def test_cache_round_trip_is_exact_and_needs_no_parse(tmp_path, monkeypatch):
    """A split parsed and cached, then read back from the cache without parsing: equal array for array (on a
    two-trial file of the published format; the session's full splits come from such a cache, and replay with
    no mismatch in the tests above)."""
    import pandas as pd

    import jaxcook.human.data as hd

    df = pd.read_pickle(human_data_path("test"))
    keep = df.workerid_num.isin(df.workerid_num.unique()[:2]) & (df.layout_name == df.layout_name.iloc[0])
    df[keep].to_pickle(tmp_path / "clean_test_trials.pickle")
    first = load_human_data("test", data_dir=tmp_path, cache_dir=tmp_path / "cache")
    assert not first.report["from_cache"] and len(first.layouts)
    monkeypatch.setattr(hd, "read_pickle", lambda path: pytest.fail("the cache should be used"))
    again = load_human_data("test", data_dir=tmp_path, cache_dir=tmp_path / "cache")
    assert again.report["from_cache"]
    for name, tr in first.layouts.items():
        got = again[name]
        for k in tr.states:
            np.testing.assert_array_equal(got.states[k], tr.states[k])
            np.testing.assert_array_equal(got.next_states[k], tr.next_states[k])
        for k in ("actions", "rewards", "trial", "step", "row"):
            np.testing.assert_array_equal(getattr(got, k), getattr(tr, k))


def test_corrupt_cache_is_rebuilt_with_a_warning(tmp_path):
    data_dir, cache = tmp_path / "data", tmp_path / "cache"
    data_dir.mkdir()
    _one_trial_frame().to_pickle(data_dir / "clean_test_trials.pickle")
    first = load_human_data("test", data_dir=data_dir, cache_dir=cache)
    assert not first.report["from_cache"] and first.num_rows == 40
    (path,) = cache.glob("test-*.npz")
    path.write_bytes(path.read_bytes()[:1000])  # truncated
    with pytest.warns(UserWarning, match="ignoring unreadable human-data cache"):
        again = load_human_data("test", data_dir=data_dir, cache_dir=cache)
    assert again.num_rows == 40 and not again.report["from_cache"]
    assert load_human_data("test", data_dir=data_dir, cache_dir=cache).report["from_cache"]  # rewritten
    with pytest.raises(ValueError, match="unknown split 'validation'"):
        load_human_data("validation")
