"""Recording: every tick of every game appended to SQLite as it happens (WAL, one transaction per tick).

Tables (schema version 1):

* ``participants(id, label, info, created)``: the people (``info``: JSON the caller chose, e.g. a study's
  answers); ``sessions(id, participant, token_sha256, created)``: the credentials handed to browsers (only a
  hash of each token is stored).
* ``games(id, layout, grid, config, seat0, seat1, participant0, participant1, status, created, started,
  ended, steps, score, end_reason, final_state)``: ``seatK`` is ``"human"`` or the partner's name.
* ``ticks(id, game, step, state, action0, action1, reward0, reward1, shaped0, shaped1, score, server_time,
  key0_client, key1_client, key0_server, key1_server, lateness)``: appended in tick order (a tick's rows are
  contiguous, so a commit writes a few pages however many games play; ``games.first_tick`` / ``last_tick``
  bound a game's rows for reading). ``state`` is the state *before* the step
  (:mod:`jaxcook.web.codec`), the actions the joint action applied to it, rewards the step's sparse and
  shaped rewards per player (engine units), ``score`` the team's sparse return after the step,
  ``server_time`` when the tick fired (unix s), ``keyK_client`` the client's clock (ms) and ``keyK_server``
  the server's (unix s) for the key that counted (NULL when the seat sent none: STAY), ``lateness`` how
  late the tick fired (s). The state after the last step is ``games.final_state``.
* ``events(id, time, game, participant, kind, detail)``: connects, disconnects, rejected messages.

One writer thread owns the only writing connection; :meth:`Recorder.write_tick` commits a whole tick (all
games' rows, games that ended, queued events) in one transaction. With ``journal_mode=WAL`` and
``synchronous=NORMAL`` a committed tick survives the server being killed (SIGKILL); only a power cut or OS
crash can lose the last transactions. Readers (exports, the admin view) open their own read-only
connections: WAL lets them read while the server writes.

:func:`backup` copies a database while the server runs (SQLite's online backup API, one read transaction: a
consistent snapshot of everything committed when it began, the WAL's commits included), checks the copy and
leaves it a single self-contained file; ``eval/backup_db.py`` is its command. Copying the ``.sqlite`` file
alone with ``cp`` while the server runs is not a backup: the latest commits may still be in the ``-wal`` file.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import hashlib
import json
import os
import sqlite3
import threading
import time
from collections.abc import Sequence
from pathlib import Path

SCHEMA_VERSION = 1

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS participants (
    id INTEGER PRIMARY KEY, label TEXT, info TEXT, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    id INTEGER PRIMARY KEY, participant INTEGER NOT NULL REFERENCES participants(id),
    token_sha256 TEXT NOT NULL UNIQUE, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS games (
    id INTEGER PRIMARY KEY, layout TEXT NOT NULL, grid TEXT NOT NULL, config TEXT NOT NULL,
    seat0 TEXT NOT NULL, seat1 TEXT NOT NULL, participant0 INTEGER, participant1 INTEGER,
    status TEXT NOT NULL, created REAL NOT NULL, started REAL, ended REAL, steps INTEGER NOT NULL DEFAULT 0,
    score REAL NOT NULL DEFAULT 0, end_reason TEXT, final_state TEXT, first_tick INTEGER, last_tick INTEGER);
CREATE TABLE IF NOT EXISTS ticks (
    id INTEGER PRIMARY KEY, game INTEGER NOT NULL, step INTEGER NOT NULL, state TEXT NOT NULL,
    action0 INTEGER NOT NULL, action1 INTEGER NOT NULL, reward0 REAL NOT NULL, reward1 REAL NOT NULL,
    shaped0 REAL NOT NULL, shaped1 REAL NOT NULL, score REAL NOT NULL, server_time REAL NOT NULL,
    key0_client REAL, key1_client REAL, key0_server REAL, key1_server REAL, lateness REAL NOT NULL);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY, time REAL NOT NULL, game INTEGER, participant INTEGER, kind TEXT NOT NULL,
    detail TEXT);
"""

TICK_COLUMNS = ("game", "step", "state", "action0", "action1", "reward0", "reward1", "shaped0", "shaped1", "score",
                "server_time", "key0_client", "key1_client", "key0_server", "key1_server", "lateness")
_INSERT_TICK = f"INSERT INTO ticks ({', '.join(TICK_COLUMNS)}) VALUES ({', '.join('?' * len(TICK_COLUMNS))})"
_INSERT_EVENT = "INSERT INTO events (time, game, participant, kind, detail) VALUES (?, ?, ?, ?, ?)"
_START_GAME = "UPDATE games SET status = 'playing', started = ?, first_tick = ? WHERE id = ?"
_END_GAME = ("UPDATE games SET status = ?, ended = ?, steps = ?, score = ?, end_reason = ?, final_state = ?, "
             "last_tick = (SELECT MAX(id) FROM ticks WHERE id >= COALESCE(games.first_tick, 0) AND game = games.id) "
             "WHERE id = ?")


class StorageError(ValueError):
    """A database the server cannot use (another schema version, not a jaxcook database)."""


def token_digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def _connect(path: Path) -> sqlite3.Connection:
    con = sqlite3.connect(path, isolation_level=None, timeout=30.0)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA synchronous=NORMAL")
    con.execute("PRAGMA foreign_keys=ON")
    return con


def open_readonly(path: str | Path) -> sqlite3.Connection:
    """A read-only connection (rows as :class:`sqlite3.Row`); the server may keep writing meanwhile."""
    path = Path(path)
    if not path.exists():
        raise StorageError(f"{path}: no such database")
    con = sqlite3.connect(f"file:{path.resolve()}?mode=ro", uri=True, timeout=30.0)
    con.row_factory = sqlite3.Row
    return con


def backup(db: str | Path, out: str | Path) -> dict[str, int]:
    """Copy database ``db`` to the new file ``out`` while a server may be writing it (the online backup API,
    in one step: a consistent snapshot), check the copy (``PRAGMA integrity_check``) and make it one file
    (rollback journal, no ``-wal``). Never overwrites: ``out`` must not exist (written as ``out.partial``, then
    renamed). Returns the rows per table of the copy."""
    src, out = Path(db), Path(out)
    if not src.is_file():
        raise StorageError(f"{src}: no such database")
    if out.exists():
        raise StorageError(f"{out} already exists; a backup never overwrites a file (name a new one)")
    if not out.parent.is_dir():
        raise StorageError(f"{out.parent}: no such folder")
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        tmp.unlink()  # a backup that stopped half-way: never a finished file
    try:
        con = sqlite3.connect(f"file:{src.resolve()}?mode=ro", uri=True, timeout=30.0)
    except sqlite3.DatabaseError as e:
        raise StorageError(f"{src}: cannot be opened ({e})") from None
    dst = sqlite3.connect(tmp)
    try:
        try:
            con.backup(dst)  # pages=-1: every page in one step, under one read transaction
        except sqlite3.DatabaseError as e:
            raise StorageError(f"{src}: not a usable SQLite database ({e})") from None
        check = dst.execute("PRAGMA integrity_check").fetchone()[0]
        if check != "ok":
            raise StorageError(f"the copy of {src} fails SQLite's integrity check: {check}")
        dst.execute("PRAGMA journal_mode=DELETE")
        tables = [r[0] for r in dst.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE "
                                            "'sqlite_%' ORDER BY name")]
        counts = {t: dst.execute(f'SELECT COUNT(*) FROM "{t}"').fetchone()[0] for t in tables}
    except BaseException:
        dst.close()
        con.close()
        tmp.unlink(missing_ok=True)
        raise
    dst.close()
    con.close()
    os.replace(tmp, out)
    return counts


def init_db(path: str | Path) -> None:
    """Create the schema (idempotent); refuse a database of another schema version."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    con = _connect(path)
    try:
        con.executescript(SCHEMA)
        row = con.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        if row is None:
            con.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        elif row[0] != str(SCHEMA_VERSION):
            raise StorageError(f"{path}: schema version {row[0]}, this jaxcook writes {SCHEMA_VERSION}")
    except sqlite3.DatabaseError as e:
        raise StorageError(f"{path}: not a usable SQLite database ({e})") from None
    finally:
        con.close()


class Recorder:
    """The single writer: a thread with its own connection; every method runs there, in submission order.

    The ``a*`` coroutines await the result without blocking the event loop. Events logged with
    :meth:`log_event` are buffered and committed with the next tick (or :meth:`flush`)."""

    def __init__(self, path: str | Path, checkpoint_every_s: float = 1.0):
        self.path = Path(path)
        init_db(self.path)
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="jaxcook-db")
        # the WAL is copied into the database by a thread of its own (a passive checkpoint never blocks the
        # writer), so a tick's commit never pays for it
        self._stop = threading.Event()
        self._checkpointer = threading.Thread(target=self._checkpoints, args=(checkpoint_every_s,), daemon=True,
                                              name="jaxcook-db-checkpoint")
        self._checkpointer.start()
        self._local = threading.local()
        self._events: list[tuple] = []
        self._lock = threading.Lock()
        self.ticks_written = 0
        self.commit_seconds = 0.0

    # -------------------------------------------------------------------------- on the writer thread
    def _con(self) -> sqlite3.Connection:
        con = getattr(self._local, "con", None)
        if con is None:
            con = self._local.con = _connect(self.path)
            con.execute("PRAGMA wal_autocheckpoint=0")
        return con

    def _checkpoints(self, every: float) -> None:
        con = _connect(self.path)
        try:
            while not self._stop.wait(every):
                try:
                    con.execute("PRAGMA wal_checkpoint(PASSIVE)")
                except sqlite3.OperationalError:  # busy: the next round will do it
                    pass
        finally:
            con.close()

    def _take_events(self) -> list[tuple]:
        with self._lock:
            events, self._events = self._events, []
        return events

    def _insert(self, sql: str, args: Sequence) -> int:
        con = self._con()
        with con:
            cur = con.execute(sql, args)
        return int(cur.lastrowid)

    def _tick(self, rows: Sequence[tuple], ended: Sequence[tuple], started: Sequence[tuple] = ()) -> float:
        t0 = time.perf_counter()
        con = self._con()
        events = self._take_events()
        con.execute("BEGIN")
        try:
            first = 0
            if rows:
                con.executemany(_INSERT_TICK, rows)
                first = con.execute("SELECT last_insert_rowid()").fetchone()[0] - len(rows) + 1
            if started:  # (started, game, index of its first row in ``rows``)
                con.executemany(_START_GAME, [(when, first + i, gid) for when, gid, i in started])
            if ended:
                con.executemany(_END_GAME, ended)
            if events:
                con.executemany(_INSERT_EVENT, events)
            con.execute("COMMIT")
        except BaseException:
            con.execute("ROLLBACK")
            raise
        self.ticks_written += len(rows)
        dt = time.perf_counter() - t0
        self.commit_seconds += dt
        return dt

    # -------------------------------------------------------------------------------- the interface
    def submit(self, fn, *args) -> concurrent.futures.Future:
        return self._pool.submit(fn, *args)

    async def arun(self, fn, *args):
        return await asyncio.wrap_future(self.submit(fn, *args))

    async def new_participant(self, label: str | None, info: dict | None) -> int:
        return await self.arun(self._insert, "INSERT INTO participants (label, info, created) VALUES (?, ?, ?)",
                               (label, json.dumps(info or {}), time.time()))

    async def new_session(self, participant: int, token: str) -> int:
        return await self.arun(self._insert, "INSERT INTO sessions (participant, token_sha256, created) "
                               "VALUES (?, ?, ?)", (participant, token_digest(token), time.time()))

    async def new_game(self, layout: str, grid: Sequence[str], config: dict, seats: Sequence[str],
                       participants: Sequence[int | None]) -> int:
        return await self.arun(self._insert, "INSERT INTO games (layout, grid, config, seat0, seat1, participant0, "
                               "participant1, status, created) VALUES (?, ?, ?, ?, ?, ?, ?, 'waiting', ?)",
                               (layout, json.dumps(list(grid)), json.dumps(config), seats[0], seats[1],
                                participants[0], participants[1], time.time()))

    async def set_participants(self, game: int, participants: Sequence[int | None]) -> None:
        await self.arun(self._insert, "UPDATE games SET participant0 = ?, participant1 = ? WHERE id = ?",
                        (participants[0], participants[1], game))

    def log_event(self, kind: str, detail: str = "", game: int | None = None, participant: int | None = None):
        """Buffer an event; it is committed with the next tick's transaction."""
        with self._lock:
            self._events.append((time.time(), game, participant, kind, detail[:500]))

    async def write_tick(self, rows: Sequence[tuple], ended: Sequence[tuple] = (), started: Sequence[tuple] = ()
                         ) -> float:
        """Commit one tick in one transaction: ``rows`` (tuples in :data:`TICK_COLUMNS` order), games that
        ``started`` ``(started, id, index of the game's first row in rows)``, games that ``ended``
        ``(status, ended, steps, score, end_reason, final_state, id)`` and the buffered events; returns the
        commit's seconds."""
        return await self.arun(self._tick, rows, ended, started)

    def _call(self, fn, args):
        con = self._con()
        con.execute("BEGIN IMMEDIATE")
        try:
            out = fn(con, *args)
            con.execute("COMMIT")
        except BaseException:
            con.execute("ROLLBACK")
            raise
        return out

    async def transaction(self, fn, *args):
        """``fn(connection, *args)`` on the writer thread inside one transaction (committed if it returns,
        rolled back if it raises), in order with the ticks: how a layer above (a study) writes its own tables."""
        return await self.arun(self._call, fn, args)

    def _recover(self, now: float) -> list[int]:
        con = self._con()
        ids = [r[0] for r in con.execute(
            "SELECT id FROM games WHERE status IN ('waiting', 'countdown', 'playing', 'paused') ORDER BY id")]
        with con:
            mine = "FROM ticks WHERE game = games.id AND id >= COALESCE(games.first_tick, 0)"
            con.executemany(
                "UPDATE games SET status = 'aborted', end_reason = 'server restarted', ended = ?, "
                f"steps = (SELECT COUNT(*) {mine}), "
                f"score = COALESCE((SELECT score {mine} ORDER BY id DESC LIMIT 1), 0), "
                f"last_tick = (SELECT MAX(id) {mine}) WHERE id = ?", [(now, gid) for gid in ids])
        return ids

    async def recover(self) -> list[int]:
        """Games a previous server left live (it was killed): marked ``aborted`` ("server restarted") with the
        steps and score of their committed ticks, which stay as they are. Returns their ids."""
        return await self.arun(self._recover, time.time())

    async def flush(self) -> None:
        await self.arun(self._tick, (), ())

    def close(self) -> None:
        self._stop.set()
        self._checkpointer.join(timeout=10)

        def _close():
            self._tick((), ())
            con = getattr(self._local, "con", None)
            if con is not None:
                con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            if con is not None:
                con.close()
                self._local.con = None

        self._pool.submit(_close).result()
        self._pool.shutdown(wait=True)
