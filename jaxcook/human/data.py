"""The 2019 human-human trials (``clean_{train,test}_trials.pickle``) as jaxcook arrays.

Each pickle is a pandas DataFrame with one row per timestep; a trial is ``(layout_name, workerid_num)``.
:func:`load_human_data` returns, per layout, every row's ``state`` and ``next_state`` as numpy arrays of
jaxcook :class:`~jaxcook.env.types.State` fields, the joint action, the reward (engine units), the trial and
the step, sorted by (trial, step) so each trial is one contiguous slice. Both layout naming schemes are
accepted (``random3`` -> ``counter_circuit``); the counter_circuit trials' start cells ((6,3) and (1,3), not
the layout's) are simply what their states say.

The first load parses the pickle (pandas, ``pip install 'jaxcook[data]'``, about 20 s per file) and writes a
compact ``.npz`` cache keyed by the file's SHA-256; later loads read the cache (no pandas, well under a
second). A malformed row raises :class:`HumanDataError` naming the trial and step; no row is ever dropped
silently: :attr:`HumanData.report` counts rows read and rows skipped by reason (none, on the published files).
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from jaxcook.env.interop import StateDictError, parse_state_string, stack_state_arrays, state_arrays_from_dict
from jaxcook.env.layouts import DIRECTIONS, LayoutError, build_layout, canonical_name, layout_spec
from jaxcook.env.types import Action

#: rewards in the web game are 5 per soup; the engine's soup value is 20
HUMAN_REWARD_SCALE = 4.0
SPLITS = ("train", "test")
CACHE_VERSION = 2
STATE_FIELDS = ("pos", "dir", "held", "held_soup", "obj", "soup_onions", "soup_tomatoes", "soup_tick", "time")
_MOVE_TO_ACTION = {tuple(int(v) for v in d): i for i, d in enumerate(DIRECTIONS)} | {(0, 0): int(Action.STAY)}
_REQUIRED = ("state", "next_state", "joint_action", "reward", "layout_name", "workerid_num", "cur_gameloop")


class HumanDataError(ValueError):
    """Human data that cannot be read; the message names the file, trial and step."""


def parse_joint_action(text) -> np.ndarray:
    """``'[[-1, 0], 'INTERACT']'`` (player 0 first) -> int32 [2] action indices."""
    if isinstance(text, str):  # a file holds a few dozen distinct strings in ~10^5 rows: each parsed once
        return np.array(_parse_joint_action_text(text), np.int32)
    return _joint_action(text, text)


@functools.lru_cache(maxsize=4096)
def _parse_joint_action_text(text: str) -> tuple[int, int]:
    return tuple(int(a) for a in _joint_action(ast.literal_eval(text), text))


def _joint_action(value, text) -> np.ndarray:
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
    """All recorded transitions of one layout (numpy; leading axis = row), sorted by (trial, step)."""

    layout: str  # canonical name
    states: dict  # State fields, each [N, ...]
    next_states: dict
    actions: np.ndarray  # int32 [N, 2]
    rewards: np.ndarray  # float32 [N] in engine units (human reward x 4)
    trial: np.ndarray  # int64 [N] workerid_num: one trial = one pair of players on this layout
    step: np.ndarray  # int32 [N] cur_gameloop: the step of the row within its trial
    row: np.ndarray  # int64 [N] index of the row in its file

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def trial_ids(self) -> np.ndarray:
        """The trials of this layout, in order."""
        return np.unique(self.trial)

    def trial_slices(self) -> dict[int, slice]:
        """trial id -> the slice of rows holding it (rows of a trial are contiguous)."""
        ids, starts, counts = np.unique(self.trial, return_index=True, return_counts=True)
        return {int(i): slice(int(s), int(s + c)) for i, s, c in zip(ids, starts, counts)}

    def select(self, rows) -> LayoutTransitions:
        """The transitions at ``rows`` (a slice, boolean mask or index array)."""
        take = lambda a: a[rows]
        return LayoutTransitions(layout=self.layout, states={k: take(v) for k, v in self.states.items()},
                                 next_states={k: take(v) for k, v in self.next_states.items()},
                                 actions=take(self.actions), rewards=take(self.rewards), trial=take(self.trial),
                                 step=take(self.step), row=take(self.row))

    def trials(self):
        """Yield ``(trial id, LayoutTransitions of that trial)``."""
        for tid, sl in self.trial_slices().items():
            yield tid, self.select(sl)


@dataclasses.dataclass
class HumanData:
    """One split of the human data: per-layout transitions and a report of what was read."""

    split: str
    layouts: dict[str, LayoutTransitions]
    report: dict  # {"rows": int, "trials": int, "skipped": {reason: count}, "source": str, "from_cache": bool}

    def __getitem__(self, layout: str) -> LayoutTransitions:
        name = canonical_name(layout)
        if name not in self.layouts:
            raise KeyError(f"no {self.split} trials on layout {name!r}; have {sorted(self.layouts)}")
        return self.layouts[name]

    def __iter__(self):
        return iter(self.layouts.values())

    @property
    def num_rows(self) -> int:
        return sum(len(t) for t in self.layouts.values())

    @property
    def num_trials(self) -> int:
        return sum(len(t.trial_ids) for t in self.layouts.values())


def read_pickle(path: str | Path):
    try:
        import pandas as pd
    except ImportError as e:  # pragma: no cover
        raise ImportError("reading the human-data pickles needs pandas: pip install 'jaxcook[data]' "
                          "(later loads read jaxcook's cache and need no pandas)") from e
    return pd.read_pickle(path)


def _grid_without_starts(rows) -> tuple[str, ...]:
    return tuple(r.replace("1", " ").replace("2", " ") for r in rows)


def _check_layout_text(text, name: str, where: str) -> None:
    """The grid recorded with a trial must be the layout its name says (guards against renamed layouts)."""
    try:
        rows = ast.literal_eval(text) if isinstance(text, str) else list(text)
    except (ValueError, SyntaxError):
        raise HumanDataError(f"{where}: unreadable layout grid {text!r:.80}") from None
    if _grid_without_starts(rows) != _grid_without_starts(layout_spec(name).grid):
        raise HumanDataError(f"{where}: the recorded grid {rows} is not layout {name!r}")


def load_transitions(path: str | Path, cook_time: int = 20) -> dict[str, LayoutTransitions]:
    """Parse every row of one human-data pickle; returns {canonical layout name: LayoutTransitions}."""
    path = Path(path)
    df = read_pickle(path)
    missing = set(_REQUIRED) - set(df.columns)
    if missing:
        raise HumanDataError(f"{path}: missing column(s) {sorted(missing)}")
    out = {}
    for raw_name, group in df.groupby("layout_name", sort=False):
        try:
            name = canonical_name(str(raw_name))
        except LayoutError as e:
            raise HumanDataError(f"{path.name}: {e}") from None
        group = group.sort_values(["workerid_num", "cur_gameloop"], kind="stable")
        terrain = np.asarray(build_layout(layout_spec(name)).terrain)
        states, next_states, actions, steps = [], [], [], []
        prev_next_text, prev_next, prev_trial, checked = None, None, None, set()
        for idx, st, nst, ja, trial, step, grid in zip(
            group.index, group["state"], group["next_state"], group["joint_action"], group["workerid_num"],
            group["cur_gameloop"], group["layout"] if "layout" in group else [None] * len(group),
        ):
            shown = int(step) if np.isfinite(step) and step == int(step) else step
            where = f"{path.name}: trial ({raw_name}, worker {trial}), step {shown} (row {idx})"
            if trial not in checked and grid is not None:
                _check_layout_text(grid, name, where)
                checked.add(trial)
            try:
                # a row's state is usually the previous row's next_state: parse each distinct text once
                if trial == prev_trial and st == prev_next_text:
                    s = prev_next
                else:
                    s = state_arrays_from_dict(parse_state_string(st), terrain, cook_time)
                ns = state_arrays_from_dict(parse_state_string(nst), terrain, cook_time)
            except (StateDictError, ValueError, SyntaxError) as e:
                raise HumanDataError(f"{where}: bad state: {e}") from None
            try:
                actions.append(parse_joint_action(ja))
            except (ValueError, SyntaxError) as e:
                raise HumanDataError(f"{where}: bad joint_action {ja!r}: {e}") from None
            if not np.isfinite(step) or step < 0 or step != int(step):
                raise HumanDataError(f"{where}: cur_gameloop must be a non-negative integer, got {step!r}")
            states.append(s)
            next_states.append(ns)
            steps.append(int(step))
            prev_next_text, prev_next, prev_trial = nst, ns, trial
        rewards = group["reward"].to_numpy(np.float64)
        if not np.all(np.isfinite(rewards)):
            i = int(np.argmax(~np.isfinite(rewards)))
            raise HumanDataError(f"{path.name}: trial ({raw_name}, worker {group['workerid_num'].iloc[i]}), "
                                 f"step {group['cur_gameloop'].iloc[i]} (row {group.index[i]}): reward is not finite")
        out[name] = LayoutTransitions(
            layout=name,
            states=stack_state_arrays(states),
            next_states=stack_state_arrays(next_states),
            actions=np.stack(actions),
            rewards=(rewards * HUMAN_REWARD_SCALE).astype(np.float32),
            trial=group["workerid_num"].to_numpy(np.int64),
            step=np.asarray(steps, np.int32),
            row=np.asarray(group.index, np.int64),
        )
    return out


# ----------------------------------------------------------------------------------------------- the cache

def default_data_dir() -> Path:
    """``$JAXCOOK_HUMAN_DATA``, else ``../shared/human_data`` beside the project (the published pickles)."""
    env = os.environ.get("JAXCOOK_HUMAN_DATA")
    if env:
        return Path(env)
    beside = Path(__file__).resolve().parents[2].parent / "shared" / "human_data"
    return beside if beside.exists() else Path("../shared/human_data")


def default_cache_dir() -> Path:
    return Path(os.environ.get("JAXCOOK_CACHE", Path.home() / ".cache" / "jaxcook")) / "human_data"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _to_npz_dict(layouts: dict[str, LayoutTransitions]) -> dict[str, np.ndarray]:
    flat = {}
    for name, tr in layouts.items():
        for k, v in tr.states.items():
            flat[f"{name}/states/{k}"] = v
        for k, v in tr.next_states.items():
            flat[f"{name}/next_states/{k}"] = v
        for k in ("actions", "rewards", "trial", "step", "row"):
            flat[f"{name}/{k}"] = getattr(tr, k)
    return flat


def _from_npz(z) -> dict[str, LayoutTransitions]:
    names = sorted({k.split("/")[0] for k in z.files if "/" in k})
    out = {}
    for name in names:
        out[name] = LayoutTransitions(
            layout=name,
            states={k: z[f"{name}/states/{k}"] for k in STATE_FIELDS},
            next_states={k: z[f"{name}/next_states/{k}"] for k in STATE_FIELDS},
            **{k: z[f"{name}/{k}"] for k in ("actions", "rewards", "trial", "step", "row")},
        )
    return out


def load_human_data(split: str = "train", data_dir: str | Path | None = None, cache_dir: str | Path | None = None,
                    use_cache: bool = True, cook_time: int = 20) -> HumanData:
    """One split (``"train"`` or ``"test"``, as published) of the 2019 human trials, cached after first parse."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; the published splits are {SPLITS}")
    path = Path(data_dir or default_data_dir()) / f"clean_{split}_trials.pickle"
    if not path.exists():
        raise FileNotFoundError(f"human data not found: {path} (set JAXCOOK_HUMAN_DATA or pass data_dir)")
    digest = _sha256(path)
    cache = Path(cache_dir or default_cache_dir()) / f"{split}-{digest[:16]}-c{cook_time}-v{CACHE_VERSION}.npz"
    layouts, from_cache = None, False
    if use_cache and cache.exists():
        try:
            with np.load(cache, allow_pickle=False) as z:
                if str(z["__sha256__"]) != digest:
                    raise ValueError("cache was written for another file")
                layouts = _from_npz(z)
            from_cache = True
        except Exception as e:  # a derived file: re-parse rather than fail
            warnings.warn(f"ignoring unreadable human-data cache {cache} ({e}); re-parsing {path.name}", stacklevel=2)
            layouts = None
    if layouts is None:
        layouts = load_transitions(path, cook_time=cook_time)
        if use_cache:
            cache.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=cache.parent, suffix=".npz.tmp")
            os.close(fd)
            try:
                with open(tmp, "wb") as f:
                    np.savez(f, __sha256__=np.asarray(digest), **_to_npz_dict(layouts))
                os.replace(tmp, cache)
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
    rows = sum(len(t) for t in layouts.values())
    report = {"rows": rows, "trials": sum(len(t.trial_ids) for t in layouts.values()), "skipped": {},
              "source": str(path), "from_cache": from_cache}
    return HumanData(split=split, layouts=layouts, report=report)
