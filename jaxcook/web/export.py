"""Recorded games out of the database: the 2019 human-data DataFrame, JSON lines, GIFs, replay data.

:func:`to_2019_frame` writes the columns of ``clean_{train,test}_trials.pickle`` (one row per tick; a game is
one trial, ``workerid_num`` = the game's id), so :func:`write_2019_pickle` + :func:`jaxcook.human.data.
load_human_data` read recorded games like the published trials, replaying through the 2019 rules with no
mismatch, and the style pipeline takes them as they are (``JAXCOOK_HUMAN_DATA=<dir> python
cluster/features.py --splits train``). Rewards follow the web game's units there (5 per soup; the loader
multiplies by 4). Extra columns name the game's seats and participants.

Everything here reads through a read-only connection: export while the server is running.
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
from collections.abc import Iterable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.env import EnvSpec, transition
from jaxcook.env.interop import state_from_arrays, state_to_dict
from jaxcook.env.layouts import DIRECTIONS, build_layout, layout_spec
from jaxcook.env.render import render_episode_gif
from jaxcook.env.types import Action, EnvParams, State
from jaxcook.human.data import HUMAN_REWARD_SCALE
from jaxcook.web.codec import decode_state, decode_states, encode_states
from jaxcook.web.storage import open_readonly

#: the 2019 files' column order
COLUMNS_2019 = ("Unnamed: 0", "Unnamed: 0.1", "cur_gameloop", "datetime", "is_leader", "joint_action", "layout",
                "layout_name", "next_state", "reward", "round_num", "round_type", "score", "state", "time_elapsed",
                "time_left", "is_wait", "completed", "run", "workerid_num", "reward_norm", "cur_gameloop_total",
                "reward_norm_total")
#: jaxcook's extra columns: who sat where (``"human"`` or the partner's name) and which participant
EXTRA_COLUMNS = ("game_id", "seat0", "seat1", "participant0", "participant1", "lateness")
#: the names the 2019 files use for the layouts (the loader reads either scheme)
DATA_NAMES = {"forced_coordination": "random0", "counter_circuit": "random3"}


class ExportError(ValueError):
    """A game that cannot be exported (no such game, no ticks); the message names it."""


@dataclasses.dataclass
class RecordedGame:
    """One game as the database holds it (numpy columns over its ``T`` recorded ticks)."""

    id: int
    layout: str
    grid: tuple[str, ...]
    config: dict
    seats: tuple[str, str]
    participants: tuple[int | None, int | None]
    status: str
    reason: str | None
    started: float | None
    ended: float | None
    states: list[str]  # [T] the state before each step (codec text)
    final_state: str | None  # the state after the last step (None if the server died mid-game)
    actions: np.ndarray  # int32 [T, 2]
    sparse: np.ndarray  # float32 [T, 2]
    shaped: np.ndarray  # float32 [T, 2]
    score: np.ndarray  # float32 [T] team sparse return after each step
    server_time: np.ndarray  # float64 [T]
    key_client: np.ndarray  # float64 [T, 2] (nan: no key)
    key_server: np.ndarray  # float64 [T, 2]
    lateness: np.ndarray  # float64 [T]

    def __len__(self) -> int:
        return len(self.states)

    @property
    def params(self) -> EnvParams:
        cook_time = int(self.config.get("cook_time", 20))
        return EnvSpec(self.layout, self.config.get("rules", "2019"), cook_time=cook_time, obs=None).params()

    @property
    def terrain(self) -> np.ndarray:
        return np.asarray(build_layout(layout_spec(self.layout)).terrain)

    def all_states(self) -> list[str]:
        """The ``T + 1`` states of the game: before each step, then after the last one (computed with the
        2019 rules from the last recorded step when the server was killed before writing it)."""
        if not self.states:
            return [self.final_state] if self.final_state else []
        final = self.final_state
        if final is None:
            last = state_from_arrays(decode_state(self.states[-1], self.terrain, len(self) - 1))
            nxt, _ = jax.jit(transition)(last, jnp.asarray(self.actions[-1]), self.params)
            final = encode_states(jax.tree.map(lambda x: np.asarray(x)[None], nxt), np.asarray([0]))[0]
        return self.states + [final]

    def state_batch(self) -> State:
        """All ``T + 1`` states stacked on a leading time axis (for GIFs and replays)."""
        return decode_states(self.all_states(), self.terrain)


def _row_float(v) -> float:
    return np.nan if v is None else float(v)


def read_game(db: str | Path | sqlite3.Connection, game: int) -> RecordedGame:
    """One recorded game (a finished one, or as far as it got)."""
    con = db if isinstance(db, sqlite3.Connection) else open_readonly(db)
    try:
        g = con.execute("SELECT * FROM games WHERE id = ?", (int(game),)).fetchone()
        if g is None:
            raise ExportError(f"no game {game} in the database")
        lo, hi = g["first_tick"] or 0, g["last_tick"] if g["last_tick"] is not None else 2**62
        ticks = con.execute("SELECT * FROM ticks WHERE id BETWEEN ? AND ? AND game = ? ORDER BY id",
                            (lo, hi, int(game))).fetchall()
    finally:
        if not isinstance(db, sqlite3.Connection):
            con.close()
    steps = [t["step"] for t in ticks]
    if steps != list(range(len(steps))):
        raise ExportError(f"game {game}: recorded steps are not 0..{len(steps) - 1}")
    pair = lambda a, b: np.asarray([[t[a], t[b]] for t in ticks], np.float64).reshape(-1, 2)  # noqa: E731
    conv = lambda a, b: np.asarray([[_row_float(t[a]), _row_float(t[b])] for t in ticks], np.float64).reshape(-1, 2)  # noqa: E731
    return RecordedGame(
        id=int(g["id"]), layout=g["layout"], grid=tuple(json.loads(g["grid"])), config=json.loads(g["config"]),
        seats=(g["seat0"], g["seat1"]), participants=(g["participant0"], g["participant1"]), status=g["status"],
        reason=g["end_reason"], started=g["started"], ended=g["ended"], states=[t["state"] for t in ticks],
        final_state=g["final_state"], actions=pair("action0", "action1").astype(np.int32),
        sparse=pair("reward0", "reward1").astype(np.float32), shaped=pair("shaped0", "shaped1").astype(np.float32),
        score=np.asarray([t["score"] for t in ticks], np.float32),
        server_time=np.asarray([t["server_time"] for t in ticks], np.float64),
        key_client=conv("key0_client", "key1_client"), key_server=conv("key0_server", "key1_server"),
        lateness=np.asarray([t["lateness"] for t in ticks], np.float64))


def game_ids(db: str | Path, statuses: Sequence[str] | None = ("over",), min_steps: int = 1) -> list[int]:
    """Ids of recorded games (by default: those that ran to their end); ``min_steps=1``: only games that
    played at least one tick."""
    con = open_readonly(db)
    try:
        rows = con.execute("SELECT id, status, first_tick FROM games ORDER BY id").fetchall()
    finally:
        con.close()
    return [r["id"] for r in rows if (statuses is None or r["status"] in statuses)
            and (min_steps < 1 or r["first_tick"] is not None)]


def _move(a: int):
    return "INTERACT" if a == Action.INTERACT else ([0, 0] if a == Action.STAY else DIRECTIONS[a].tolist())


def joint_action_2019(actions) -> list:
    """Indices -> the 2019 files' joint action (``[[dx, dy], 'INTERACT']``, STAY = ``[0, 0]``)."""
    return [_move(int(a)) for a in actions]


def _dicts_2019(game: RecordedGame) -> list[str]:
    batch = jax.tree.map(np.asarray, game.state_batch())
    params = game.params
    out = []
    for t in range(batch.pos.shape[0]):
        s = jax.tree.map(lambda x, t=t: x[t], batch)
        d = state_to_dict(s, params, fmt="2019")
        d["order_list"] = ["onion"]
        d["pot_explosion"] = False
        out.append(str(d))
    return out


def to_2019_frame(db: str | Path, games: Iterable[int] | None = None):
    """The 2019 human-data DataFrame of recorded games (default: every game that ran to its end)."""
    import pandas as pd  # the 'data' extra

    ids = list(games) if games is not None else game_ids(db)
    frames, rounds = [], {}
    for gid in ids:
        g = read_game(db, gid)
        if len(g) == 0:
            raise ExportError(f"game {gid} has no recorded ticks")
        texts = _dicts_2019(g)
        hz = float(g.config.get("tick_hz", 6.67))
        total_s = float(g.config.get("steps", len(g))) / hz
        elapsed = g.server_time - g.server_time[0] + 1.0 / hz
        who = next((p for p in g.participants if p is not None), None)
        rounds[who] = rounds.get(who, 0) + 1
        reward = g.sparse.sum(1) / HUMAN_REWARD_SCALE
        joint = [str(joint_action_2019(a)) for a in g.actions]
        n = len(g)
        frames.append(pd.DataFrame({
            "cur_gameloop": np.arange(n, dtype=np.float64), "datetime": g.server_time * 1000.0,
            "is_leader": np.ones(n, bool), "joint_action": joint, "layout": [str(list(g.grid))] * n,
            "layout_name": [DATA_NAMES.get(g.layout, g.layout)] * n, "next_state": texts[1:],
            "reward": reward.astype(np.float64), "round_num": np.full(n, float(rounds[who])),
            "round_type": [g.config.get("round_type", "main")] * n,
            "score": (g.score / HUMAN_REWARD_SCALE).astype(np.float64), "state": texts[:-1],
            "time_elapsed": elapsed, "time_left": np.maximum(np.round(total_s - elapsed), 0.0),
            "is_wait": (g.actions == Action.STAY).all(1), "completed": np.full(n, g.status == "over"),
            "run": ["jaxcook-web"] * n, "workerid_num": np.full(n, g.id, np.int64),
            "reward_norm": reward * HUMAN_REWARD_SCALE, "cur_gameloop_total": np.full(n, n, np.int64),
            "reward_norm_total": np.full(n, float(g.score[-1])),
            "game_id": np.full(n, g.id, np.int64), "seat0": [g.seats[0]] * n, "seat1": [g.seats[1]] * n,
            "participant0": [g.participants[0]] * n, "participant1": [g.participants[1]] * n,
            "lateness": g.lateness}))
    if not frames:
        raise ExportError("no games to export")
    df = pd.concat(frames, ignore_index=True)
    df.insert(0, "Unnamed: 0.1", np.arange(len(df), dtype=np.int64))
    df.insert(0, "Unnamed: 0", np.arange(len(df), dtype=np.int64))
    return df[list(COLUMNS_2019) + list(EXTRA_COLUMNS)]


def write_2019_pickle(db: str | Path, out_dir: str | Path, split: str = "train", games: Iterable[int] | None = None
                      ) -> Path:
    """``<out_dir>/clean_<split>_trials.pickle``: read it with ``load_human_data(split, data_dir=out_dir)``."""
    out = Path(out_dir) / f"clean_{split}_trials.pickle"
    out.parent.mkdir(parents=True, exist_ok=True)
    to_2019_frame(db, games).to_pickle(out)
    return out


def write_jsonl(db: str | Path, path: str | Path, games: Iterable[int] | None = None) -> int:
    """One JSON object per tick (2019-format state dict, joint action as indices and as in 2019, rewards,
    times); returns the number of lines."""
    ids = list(games) if games is not None else game_ids(db, statuses=None)
    n = 0
    with open(path, "w") as f:
        for gid in ids:
            g = read_game(db, gid)
            texts = _dicts_2019(g) if len(g) else []
            for t in range(len(g)):
                f.write(json.dumps({
                    "game": g.id, "layout": g.layout, "step": t, "seats": list(g.seats),
                    "participants": list(g.participants), "state": json.loads(g.states[t]),
                    "state_2019": texts[t], "joint_action": g.actions[t].tolist(),
                    "joint_action_2019": joint_action_2019(g.actions[t]), "sparse": g.sparse[t].tolist(),
                    "shaped": g.shaped[t].tolist(), "score": float(g.score[t]), "server_time": g.server_time[t],
                    "key_client": [None if np.isnan(v) else v for v in g.key_client[t]],
                    "key_server": [None if np.isnan(v) else v for v in g.key_server[t]],
                    "lateness": g.lateness[t]}) + "\n")
                n += 1
    return n


def write_gif(db: str | Path, game: int, path, tile_px: int = 48, fps: float | None = None) -> int:
    """An animated GIF of one game (``render_episode_gif``), at the game's tick rate by default."""
    g = read_game(db, game)
    if len(g) == 0:
        raise ExportError(f"game {game} has no recorded ticks")
    return render_episode_gif(g.state_batch(), g.params, path, fps=fps or float(g.config.get("tick_hz", 6.67)),
                              tile_px=tile_px)


def replay_data(db: str | Path | sqlite3.Connection, game: int) -> dict:
    """Everything the page's replay view draws (states as codec objects, so the page decodes nothing new)."""
    g = read_game(db, game)
    return {"game": g.id, "layout": {"name": g.layout, "grid": list(g.grid)}, "config": g.config,
            "seats": list(g.seats), "participants": list(g.participants), "status": g.status, "reason": g.reason,
            "cook_time": int(g.config.get("cook_time", 20)), "tick_hz": float(g.config.get("tick_hz", 6.67)),
            "states": [json.loads(s) for s in g.all_states()], "actions": g.actions.tolist(),
            "score": [0.0] + g.score.tolist(), "lateness_ms": (g.lateness * 1e3).round(2).tolist()}
