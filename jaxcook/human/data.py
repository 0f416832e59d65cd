"""The 2019 human-human trials (``clean_{train,test}_trials.pickle``) as jaxcook arrays.

Each pickle is a pandas DataFrame with one row per timestep; a trial is ``(layout_name, workerid_num)``.
:func:`load_transitions` parses every row (``state``, ``next_state``, ``joint_action``, ``reward``) into
numpy arrays of jaxcook state fields, grouped by layout, so they can be stepped in one vmapped batch.
pandas is needed only here (``pip install jaxcook[data]``). A malformed row raises
:class:`HumanDataError` naming the trial and the step; nothing is silently dropped.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np

from jaxcook.env.interop import StateDictError, parse_state_string, state_arrays_from_dict, stack_state_arrays
from jaxcook.env.layouts import DIRECTIONS, build_layout, canonical_name, layout_spec
from jaxcook.env.types import Action

#: rewards in the web game are 5 per soup; the engine's soup value is 20
HUMAN_REWARD_SCALE = 4.0
_MOVE_TO_ACTION = {tuple(int(v) for v in d): i for i, d in enumerate(DIRECTIONS)} | {(0, 0): int(Action.STAY)}


class HumanDataError(ValueError):
    """A row of the human data that cannot be read; the message names the trial and step."""


def parse_joint_action(text) -> np.ndarray:
    """``'[[-1, 0], 'INTERACT']'`` (player 0 first) -> int32 [2] action indices."""
    value = ast.literal_eval(text) if isinstance(text, str) else text
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"a joint action is a pair of actions, got {text!r}")
    out = np.zeros((2,), np.int32)
    for i, a in enumerate(value):
        if isinstance(a, str):
            if a.upper() != "INTERACT":
                raise ValueError(f"unknown action {a!r} for player {i}")
            out[i] = Action.INTERACT
        else:
            try:
                key = tuple(int(v) for v in a)
            except (TypeError, ValueError):
                raise ValueError(f"unknown action {a!r} for player {i}") from None
            if key not in _MOVE_TO_ACTION:
                raise ValueError(f"unknown move {a!r} for player {i}")
            out[i] = _MOVE_TO_ACTION[key]
    return out


@dataclasses.dataclass
class LayoutTransitions:
    """All recorded transitions of one layout (numpy; leading axis = row)."""

    layout: str  # canonical name
    states: dict  # State fields, each [N, ...]
    next_states: dict
    actions: np.ndarray  # int32 [N, 2]
    rewards: np.ndarray  # float32 [N] in engine units (human reward x 4)
    trial: np.ndarray  # int64 [N] workerid_num
    row: np.ndarray  # int64 [N] index of the row in its file


def read_pickle(path: str | Path):
    try:
        import pandas as pd
    except ImportError as e:  # pragma: no cover
        raise ImportError("reading the human-data pickles needs pandas: pip install 'jaxcook[data]'") from e
    return pd.read_pickle(path)


def load_transitions(path: str | Path, cook_time: int = 20) -> dict[str, LayoutTransitions]:
    """Parse every row of one human-data pickle; returns {canonical layout name: LayoutTransitions}."""
    df = read_pickle(path)
    required = {"state", "next_state", "joint_action", "reward", "layout_name", "workerid_num"}
    missing = required - set(df.columns)
    if missing:
        raise HumanDataError(f"{path}: missing column(s) {sorted(missing)}")
    out = {}
    for raw_name, group in df.groupby("layout_name", sort=False):
        name = canonical_name(str(raw_name))
        terrain = np.asarray(build_layout(layout_spec(name)).terrain)
        states, next_states, actions = [], [], []
        for idx, st, nst, ja, trial in zip(
            group.index, group["state"], group["next_state"], group["joint_action"], group["workerid_num"]
        ):
            where = f"{Path(path).name}: trial ({raw_name}, worker {trial}), row {idx}"
            try:
                states.append(state_arrays_from_dict(parse_state_string(st), terrain, cook_time))
                next_states.append(state_arrays_from_dict(parse_state_string(nst), terrain, cook_time))
            except StateDictError as e:
                raise HumanDataError(f"{where}: bad state: {e}") from None
            try:
                actions.append(parse_joint_action(ja))
            except (ValueError, SyntaxError) as e:
                raise HumanDataError(f"{where}: bad joint_action {ja!r}: {e}") from None
        rewards = group["reward"].to_numpy(np.float32) * HUMAN_REWARD_SCALE
        if not np.all(np.isfinite(rewards)):
            bad = group.index[~np.isfinite(rewards)][0]
            raise HumanDataError(f"{Path(path).name}: row {bad}: reward is not finite")
        out[name] = LayoutTransitions(
            layout=name,
            states=stack_state_arrays(states),
            next_states=stack_state_arrays(next_states),
            actions=np.stack(actions),
            rewards=rewards,
            trial=group["workerid_num"].to_numpy(np.int64),
            row=np.asarray(group.index, np.int64),
        )
    return out
