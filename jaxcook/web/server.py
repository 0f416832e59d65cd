"""The play server's live side: participants, games and the tick loops (:class:`PlayServer`, :class:`TickLoop`).

:class:`PlayServer` is what a study builds on (``jaxcook.study``, an :class:`~jaxcook.web.extension.Extension`):
it creates participants and sessions (:mod:`jaxcook.web.sessions`: an unguessable token binds one browser to one
seat of one game), starts games configured by the caller (:class:`~jaxcook.web.games.GameConfig`: layout, seats,
length, tick rate), pairs two people in the lobby for human-human games, seats and unseats the connections of
:mod:`jaxcook.web.transport`, and calls the hooks in :attr:`PlayServer.end_hooks` when a game ends (after its
last tick is committed).

One :class:`TickLoop` per tick rate runs as a background task (started in the app's lifespan). Each tick:
admit games whose countdown ended, take every seat's latest key (STAY if none), run the jitted tick for the
whole batch off the event loop, then commit the tick to SQLite (one transaction for all games), then
broadcast the new states. Nothing in a tick waits on a client: each connection has a queue in which a newer
state replaces an unsent older one, sent by the server's outbox a slice of connections at a time (a send that
has to wait for its client finishes on its own), so a slow browser only skips frames.

Everything that changes the batch (adding, pausing, removing games) happens on the event loop between jitted
calls; the call itself gets copies of its inputs.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import dataclasses
import inspect
import itertools
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from jaxcook.env.render import COLORS, PLAYER_COLORS
from jaxcook.web.codec import BatchEncoder, encode_states
from jaxcook.web.collector import CollectorPacer
from jaxcook.web.games import DEFAULT_BUCKETS, Arena, GameConfig, GameConfigError, TickEngine
from jaxcook.web.messages import PlayRequest
from jaxcook.web.partners import HUMAN, Partner
from jaxcook.web.sessions import Lobby, Session, SessionTable
from jaxcook.web.storage import Recorder
from jaxcook.web.transport import LIVE, Connection, Outbox, handle_websocket

log = logging.getLogger("jaxcook.web")



_DEFAULT_PORTS = {"http": 80, "https": 443}


def origin_of(url: str) -> tuple[str, str, int] | None:
    """``(scheme, host, port)`` of an origin or URL (``https://Study.Example.org`` -> ``("https",
    "study.example.org", 443)``); None for an opaque origin (``null``) or anything that is no http(s) origin."""
    try:
        parts = urlsplit(url.strip())
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in ("http", "https") or not parts.hostname:
        return None
    return parts.scheme, parts.hostname.lower(), port or _DEFAULT_PORTS[parts.scheme]


def check_public_origin(url: str) -> str:
    """A public origin as the server is told it (``https://study.example.org``, an optional port, no path),
    normalised; ``ValueError`` naming the problem otherwise."""
    o = origin_of(url) if isinstance(url, str) else None
    parts = urlsplit(url) if o is not None else None
    if o is None or parts.path not in ("", "/") or parts.query or parts.fragment or parts.username:
        raise ValueError(f"public origin {url!r}: expected scheme://host[:port] (http or https, no path), e.g. "
                         "https://study.example.org")
    scheme, host, port = o
    return f"{scheme}://{host}" + ("" if port == _DEFAULT_PORTS[scheme] else f":{port}")


class PlayError(ValueError):
    """A request the server refuses (unknown partner or layout, no such session); ``status`` is the HTTP code."""

    def __init__(self, message: str, status: int = 400):
        super().__init__(message)
        self.status = status


@dataclasses.dataclass(frozen=True)
class ServerConfig:
    """Everything a server is started with. ``admin_token`` must be set (the script generates one and
    prints a one-time URL when none is given); ``game`` holds the defaults of games the page starts."""

    db: Path
    admin_token: str
    partners: tuple[Partner, ...] = ()
    layouts: tuple[str, ...] = ("cramped_room",)
    game: GameConfig = GameConfig()
    buckets: tuple[int, ...] = DEFAULT_BUCKETS
    open_play: bool = True  # the page may start games itself (POST /api/play); a study turns this off
    human_seat: int = 0  # the person's seat in human-AI games started from the page
    seed: int = 0
    key_rate: float = 30.0  # key messages per second per connection (a token bucket)
    key_burst: float = 30.0
    max_rejected: int = 100  # rejected messages before a connection is closed
    warm_all: bool = True  # compile every bucket at start (the first before serving, the rest in background)
    # the collector's full passes (hundreds of ms with 1,000 connections) run only between ticks, every
    # full_gc_s seconds, instead of whenever CPython's heuristics fire; None leaves the collector alone
    full_gc_s: float | None = 60.0
    #: the origins the site is served under to the internet (``https://study.example.org``, behind a TLS proxy
    #: or with uvicorn's TLS): their host names pass the Host check and they pass the cross-site check
    public_origins: tuple[str, ...] = ()

    def validate(self) -> ServerConfig:
        if not isinstance(self.admin_token, str) or len(self.admin_token) < 16:
            raise ValueError("admin_token must be set (16+ characters); never a default")
        if self.human_seat not in (0, 1):
            raise ValueError(f"human_seat must be 0 or 1, got {self.human_seat}")
        if not self.key_rate > 0 or not self.key_burst >= 1:
            raise ValueError("key_rate must be > 0 and key_burst >= 1")
        if self.full_gc_s is not None and not self.full_gc_s > 0:
            raise ValueError("full_gc_s must be > 0 seconds, or None")
        if isinstance(self.public_origins, str):
            raise ValueError("public_origins must be a sequence of origins, not one string")
        return dataclasses.replace(self, public_origins=tuple(check_public_origin(o) for o in self.public_origins))


@dataclasses.dataclass(frozen=True)
class GameResult:
    """What the end hooks receive."""

    game: int
    config: GameConfig
    seats: tuple[str, str]
    participants: tuple[int | None, int | None]
    status: str  # "over" (ran to its end) or "aborted"
    reason: str
    steps: int
    score: float


class Game:
    """One game: its config, who sits where, its status and, while it plays, its slot in a batch."""

    _unrecorded = itertools.count(-1, -1)

    def __init__(self, gid: int, config: GameConfig, loop: TickLoop, grid: Sequence[str], now: float):
        self.id = gid
        self.config = config
        self.loop = loop
        self.grid = tuple(grid)
        self.sessions: list[Session | None] = [None, None]
        self.conns: list[Connection | None] = [None, None]
        self.status = "waiting"
        self.reason = ""
        self.step = 0
        self.score = 0.0
        self.slot: int | None = None
        self.start_at: float | None = None
        self.unattended_since: float | None = now  # when a human seat last lacked a connection
        self.state_text = ""
        self.queued = False

    @property
    def human_seats(self) -> list[int]:
        return [i for i, s in enumerate(self.config.seats) if s == HUMAN]

    @property
    def ai_seat(self) -> tuple[str | None, int]:
        for i, s in enumerate(self.config.seats):
            if s != HUMAN:
                return s, i
        return None, 0

    @property
    def connected(self) -> bool:
        return all(self.conns[i] is not None for i in self.human_seats)

    @property
    def participants(self) -> tuple[int | None, int | None]:
        return tuple(s.participant if s is not None else None for s in self.sessions)

    def status_message(self, now: float) -> dict:
        msg = {"type": "status", "status": self.status, "reason": self.reason}
        if self.status == "countdown" and self.start_at is not None:
            msg["seconds"] = round(max(self.start_at - now, 0.0), 2)
            msg["queued"] = self.queued
        if self.status in ("paused", "waiting") and self.unattended_since is not None:
            msg["grace"] = round(max(self.config.grace_s - (now - self.unattended_since), 0.0), 1)
        return msg

    def broadcast(self, text: str, state: bool = False) -> None:
        for c in self.conns:
            if c is not None:
                c.push(text, state)


def _fmt_score(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:.6g}"


class TickLoop:
    """The fixed-rate tick of one rate's batch, as a background task."""

    def __init__(self, server: PlayServer, tick_hz: float):
        self.server = server
        self.tick_hz = tick_hz
        self.period = 1.0 / tick_hz
        self.arena = Arena(server.engine)
        self.encoder = BatchEncoder()
        self.pending: set[Game] = set()  # waiting / countdown: not in the batch yet
        self.paused: set[Game] = set()
        self.ending: list[tuple[Game, str, str]] = []
        self.task: asyncio.Task | None = None
        self.ticks = 0
        self.missed = 0
        self.lateness: collections.deque = collections.deque(maxlen=200_000)
        # (live games, step s, commit s, broadcast s, whole tick s)
        self.timings: collections.deque = collections.deque(maxlen=200_000)

    def start(self) -> None:
        self.task = asyncio.ensure_future(self._run())

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        due = loop.time() + self.period
        while True:
            delay = due - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            now = loop.time()
            late = now - due
            if late > self.period:  # overloaded: skip the ticks we cannot make up (counted)
                skip = int(late // self.period)
                self.missed += skip
                due += skip * self.period
                late = now - due
            due += self.period
            try:
                await self.tick(now, time.time(), late)
            except asyncio.CancelledError:
                raise
            except Exception:  # a bug in a tick must not stop every game
                log.exception("tick failed")
            self.server.maybe_full_gc()

    def request_end(self, game: Game, status: str, reason: str) -> None:
        if game.status in LIVE and all(g is not game for g, _, _ in self.ending):
            self.ending.append((game, status, reason))

    async def tick(self, now: float, wall: float, late: float) -> None:
        """One tick: admit games whose countdown ended, step the batch, end what ended, commit, broadcast."""
        self.ticks += 1
        started = self._admit(now)
        slots = np.nonzero(self.arena.active)[0]
        games = [self.arena.slots[slot] for slot in slots.tolist()]  # slots may move when the batch shrinks below
        rows, texts, step_s = await self._step(slots, games, wall, late) if len(slots) else ([], [], 0.0)
        ended, finished = self._end_requested(wall)
        first_row = {id(g): i for i, g in enumerate(g for g in games if g.config.record)}
        begun = [(wall, g.id, first_row[id(g)]) for g in started if g.config.record and id(g) in first_row]
        server = self.server
        commit_s = await server.recorder.write_tick(rows, ended, begun) if (rows or ended or begun) else 0.0
        t2 = time.perf_counter()
        for g in started:
            g.broadcast(json.dumps(g.status_message(now)))
        for i, g in enumerate(games):
            g.broadcast(f'{{"type":"state","step":{g.step},"score":{_fmt_score(g.score)},'
                        f'"state":{texts[i]}}}', state=True)
        for g in finished:
            if g.status == "over" or g.step:  # the last state, then the end
                g.broadcast(f'{{"type":"state","step":{g.step},"score":{_fmt_score(g.score)},'
                            f'"state":{g.state_text}}}', state=True)
            g.broadcast(json.dumps({"type": "over", "status": g.status, "reason": g.reason, "score": g.score,
                                    "steps": g.step, "game": g.id, "recorded": g.config.record}))
            server.game_ended(g)
        if len(slots) or finished:
            self.lateness.append(late)
            self.timings.append((len(slots), step_s, commit_s, time.perf_counter() - t2,
                                 asyncio.get_running_loop().time() - now))

    def _admit(self, now: float) -> list[Game]:
        """Put the games whose countdown ended into the batch (queued while it is full); end the ones whose
        grace ran out. The games that started."""
        arena, started = self.arena, []
        for g in list(self.pending):
            if g.status == "countdown" and g.start_at is not None and now >= g.start_at:
                name, seat = g.ai_seat
                slot = arena.add(g, g.config.layout, g.config.rules, g.config.cook_time, g.config.steps, name, seat)
                if slot is None:
                    if not g.queued:
                        g.queued = True
                        g.broadcast(json.dumps(g.status_message(now)))
                    continue
                g.slot, g.status, g.queued = slot, "playing", False
                g.state_text = encode_states(arena.state, np.asarray([slot]))[0]
                self.pending.discard(g)
                started.append(g)
            elif g.unattended_since is not None and now - g.unattended_since > g.config.grace_s:
                self.request_end(g, "aborted", "nobody came" if g.step == 0 and g.status == "waiting"
                                 else "disconnected")
        for g in list(self.paused):
            if g.unattended_since is not None and now - g.unattended_since > g.config.grace_s:
                self.request_end(g, "aborted", "disconnected")
        return started

    async def _step(self, slots: np.ndarray, games: list[Game], wall: float, late: float):
        """The jitted tick off the event loop; each game's score, step and new state text, and the rows to
        record. ``(rows, state texts, seconds of the jitted call)``."""
        arena = self.arena
        inputs, kc, ks = arena.snapshot()
        out = await asyncio.get_running_loop().run_in_executor(self.server.executor, arena.run, inputs, kc, ks)
        texts = self.encoder.encode(arena.state, slots)
        joint, sparse, shaped = out.joint.tolist(), out.sparse.tolist(), out.shaped.tolist()
        kc, ks = out.key_client.tolist(), out.key_server.tolist()
        rows = []
        for i, (slot, g) in enumerate(zip(slots.tolist(), games)):
            r = sparse[slot]
            g.score += r[0] + r[1]
            if g.config.record:
                a, sh, c, s = joint[slot], shaped[slot], kc[slot], ks[slot]
                rows.append((g.id, g.step, g.state_text, a[0], a[1], r[0], r[1], sh[0], sh[1], g.score, wall,
                             None if math.isnan(c[0]) else c[0], None if math.isnan(c[1]) else c[1],
                             None if math.isnan(s[0]) else s[0], None if math.isnan(s[1]) else s[1], late))
            g.step += 1
            g.state_text = texts[i]
            if g.step >= g.config.steps:
                self.request_end(g, "over", "completed")
        return rows, texts, out.seconds

    def _end_requested(self, wall: float) -> tuple[list, list[Game]]:
        """End the games asked to end this tick (out of the batch, their sessions freed): the rows that record
        their end, and the games."""
        ended, finished = [], []
        for g, status, reason in self.ending:
            g.status, g.reason = status, reason
            if g.slot is not None:
                self.arena.remove(g.slot)
                g.slot = None
            self.pending.discard(g)
            self.paused.discard(g)
            self.server.forget(g)
            finished.append(g)
            if g.config.record:
                ended.append((status, wall, g.step, g.score, reason, g.state_text or None, g.id))
        self.ending = []
        return ended, finished


class PlayServer:
    """Participants, sessions, games and the tick loops of one server (see the module docstring)."""

    def __init__(self, config: ServerConfig):
        self.config = config.validate()
        self.partners = {p.name: p for p in config.partners}
        if HUMAN in self.partners:
            raise ValueError(f"{HUMAN!r} is the name of a person's seat, not a partner name")
        self.engine = TickEngine(config.partners, config.layouts, config.buckets, seed=config.seed)
        self.layouts = self.engine.layouts
        layout = config.game.layout if config.game.layout in self.layouts else self.layouts[0]
        self.game_defaults = dataclasses.replace(config.game, layout=layout, seats=(HUMAN, HUMAN)).validate(
            self.partners, self.layouts)
        self.recorder: Recorder | None = None
        self.executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="jaxcook-tick")
        self.sessions = SessionTable()
        self.games: dict[int, Game] = {}
        self.lobby = Lobby()
        self.loops: dict[float, TickLoop] = {}
        self.end_hooks: list[Callable[[GameResult], Any]] = []
        #: coroutines run at the end of :meth:`start` (the database is open): how a study loads its state
        self.start_hooks: list[Callable[[], Any]] = []
        #: called first when the server stops (a study stops its own background tasks)
        self.stop_hooks: list[Callable[[], Any]] = []
        self._games_ended = False
        self.recovered: list[int] = []  # games a killed predecessor left live, marked aborted at start
        self.messages_in = 0
        self.messages_out = 0
        self.outbox = Outbox()  # every connection's sends
        self.rejected: collections.Counter = collections.Counter()
        self.started = False
        self._warmer: concurrent.futures.Future | None = None
        self.log = log.info
        self.collector = CollectorPacer(self.config.full_gc_s)

    # ------------------------------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        """Open the database, compile the first bucket (the rest in the background), start the default loop."""
        self.recorder = Recorder(self.config.db)
        self.recovered = await self.recorder.recover()
        if self.recovered:
            self.log(f"{len(self.recovered)} game(s) left live by a stopped server marked aborted: {self.recovered}")
        loop = asyncio.get_running_loop()
        first = self.engine.buckets[0]
        await loop.run_in_executor(self.executor, self.engine.warm, first, self.log)
        if self.config.warm_all and len(self.engine.buckets) > 1:
            self._warmer = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="jaxcook-warm") \
                .submit(lambda: [self.engine.warm(b, self.log) for b in self.engine.buckets[1:]])
        self.loop_for(self.game_defaults.tick_hz)
        self.started = True
        self.collector.start()
        for hook in self.start_hooks:
            r = hook()
            if inspect.isawaitable(r):
                await r
        self.log(f"ready: {len(self.partners)} partner(s), layouts {list(self.layouts)}")

    async def end_games(self, reason: str = "server stopped", code: int = 1012) -> None:
        """Stop ticking and end every live game as aborted (``reason``): committed first, then each player is
        sent the final "over", then closed with ``code`` (1012: the service restarts; come back later). Run
        once, before uvicorn closes the connections (:class:`jaxcook.web.app.GracefulServer`), or by
        :meth:`stop`."""
        if self._games_ended:
            return
        self._games_ended = True
        for tl in self.loops.values():
            if tl.task is not None:
                tl.task.cancel()
        for tl in self.loops.values():
            if tl.task is not None:
                try:
                    await tl.task
                except (asyncio.CancelledError, Exception):
                    pass
        wall = time.time()
        ended, finished = [], []
        for g in list(self.games.values()):
            if g.status in LIVE:
                g.status, g.reason = "aborted", reason
                finished.append(g)
                if g.config.record:
                    ended.append((g.status, wall, g.step, g.score, g.reason, g.state_text or None, g.id))
        if ended and self.recorder is not None:
            await self.recorder.write_tick((), ended)
        for g in finished:
            g.broadcast(json.dumps({"type": "over", "status": g.status, "reason": g.reason, "score": g.score,
                                    "steps": g.step, "game": g.id, "recorded": g.config.record}))
        await asyncio.gather(*(c.close(code, reason) for g in finished for c in g.conns if c is not None),
                             return_exceptions=True)

    async def stop(self) -> None:
        """Run the stop hooks, end the games still live (:meth:`end_games`, "server stopped"), close the
        database."""
        for hook in self.stop_hooks:
            try:
                r = hook()
                if inspect.isawaitable(r):
                    await r
            except Exception:
                log.exception("a stop hook failed")
        await self.end_games()
        if self.recorder is not None:
            self.recorder.close()
        self.executor.shutdown(wait=False)
        self.collector.stop()
        self.outbox.stop()

    def maybe_full_gc(self) -> None:
        """After a tick: the collector's paced full pass (:class:`~jaxcook.web.collector.CollectorPacer`)."""
        self.collector.after_tick(idle=not any(g.status in ("countdown", "playing", "paused")
                                               for g in self.games.values()))

    def extend(self, ext) -> None:
        """Register an :class:`~jaxcook.web.extension.Extension`'s hooks: at start its tables (one transaction),
        then its ``on_start``; its ``on_stop`` first at stop; its ``on_game_end`` for every game that ends."""

        async def start():
            await self.transaction(ext.create_tables)
            await ext.on_start()

        self.start_hooks.append(start)
        self.stop_hooks.append(ext.on_stop)
        self.end_hooks.append(ext.on_game_end)

    async def transaction(self, fn, *args):
        """``fn(con, *args)`` in one transaction on the server's database, in order with the ticks; its result."""
        return await self.recorder.transaction(fn, *args)

    async def record_participants(self, g: Game) -> None:
        """Write who sits in ``g`` now (after :meth:`seat` filled a lobby game's second seat)."""
        if g.config.record:
            await self.recorder.set_participants(g.id, g.participants)

    def loop_for(self, tick_hz: float) -> TickLoop:
        key = round(float(tick_hz), 6)
        if key not in self.loops:
            tl = self.loops[key] = TickLoop(self, key)
            tl.start()
        return self.loops[key]

    # ---------------------------------------------------------------------------- people and games
    async def new_participant(self, label: str | None = None, info: dict | None = None) -> int:
        return await self.recorder.new_participant(label, info)

    async def new_session(self, participant: int, may_replay: bool = True) -> Session:
        return await self.sessions.new(self.recorder, participant, may_replay)

    def session(self, token: str | None) -> Session | None:
        return self.sessions.get(token)

    async def create_game(self, config: GameConfig, humans: Sequence[Session | None]) -> Game:
        """Start a game: ``humans[k]`` sits in the k-th human seat (``None``: a seat left open, e.g. for the
        lobby). The game waits until every human seat is connected, counts down, then plays."""
        config = config.validate(self.partners, self.layouts)
        for s in config.seats:
            if s != HUMAN and self.partners[s].layout not in (None, config.layout):
                p = self.partners[s]
                raise GameConfigError(f"partner {s!r} was trained on {p.layout}; it cannot play {config.layout}")
            why = None if s == HUMAN else self.partners[s].mismatch(config.rules, config.cook_time, config.steps)
            if why:
                raise GameConfigError(why)
        seats = [i for i, s in enumerate(config.seats) if s == HUMAN]
        humans = list(humans) + [None] * (len(seats) - len(humans))
        if len(humans) != len(seats):
            raise GameConfigError(f"{len(humans)} people for {len(seats)} human seats")
        for s in humans:
            if s is not None and s.game is not None and s.game.status in LIVE:
                raise PlayError(f"session is already in live game {s.game.id}", 409)
        tl = self.loop_for(config.tick_hz)
        grid = self.engine.grids[config.layout]
        if config.record:
            participants = [None, None]
            for seat, s in zip(seats, humans):
                participants[seat] = s.participant if s is not None else None
            gid = await self.recorder.new_game(config.layout, grid, config.to_json(), config.seats, participants)
        else:
            gid = next(Game._unrecorded)
        g = Game(gid, config, tl, grid, asyncio.get_running_loop().time())
        self.games[gid] = g
        for seat, s in zip(seats, humans):
            if s is not None:
                self._seat(g, seat, s)
        tl.pending.add(g)
        return g

    def seat(self, g: Game, seat: int, s: Session) -> None:
        """Put session ``s`` in seat ``seat`` of waiting game ``g`` (a lobby's second person)."""
        self._seat(g, seat, s)

    def _seat(self, g: Game, seat: int, s: Session) -> None:
        g.sessions[seat] = s
        s.game, s.seat = g, seat
        s.games.append(g.id)
        if g.conns[seat] is None and g.unattended_since is None:  # the grace clock runs until they connect
            g.unattended_since = asyncio.get_running_loop().time()

    async def play(self, req: PlayRequest) -> tuple[Session, Game]:
        """The page's "play" button: a partner from the menu (or ``"human"``: the lobby) on a layout."""
        if not self.config.open_play:
            raise PlayError("this server starts games itself (open play is off)", 403)
        if req.partner != HUMAN and req.partner not in self.partners:
            raise PlayError(f"unknown partner {req.partner!r}; choose one of {sorted(self.partners) + [HUMAN]}")
        layout = req.layout or (self.partners[req.partner].layout if req.partner != HUMAN else None)
        if layout not in self.layouts:
            if req.layout is not None:
                raise PlayError(f"unknown layout {req.layout!r}; this server has {list(self.layouts)}")
            layout = self.layouts[0]
        if req.token is not None:
            session = self.session(req.token)
            if session is None:
                raise PlayError("unknown session token", 401)
            if session.game is not None and session.game.status in LIVE:
                return session, session.game
        else:
            session = await self.new_session(await self.new_participant())
        base = dataclasses.replace(self.game_defaults, layout=layout)
        if req.partner == HUMAN:
            key = (layout, base.steps, base.tick_hz)
            g = self.lobby.take(key)
            if g is not None:
                self._seat(g, 1, session)
                if g.config.record:
                    await self.recorder.set_participants(g.id, g.participants)
                return session, g
            g = await self.create_game(dataclasses.replace(base, seats=(HUMAN, HUMAN)), [session, None])
            self.lobby.open(key, g)
            return session, g
        seats = (HUMAN, req.partner) if self.config.human_seat == 0 else (req.partner, HUMAN)
        return session, await self.create_game(dataclasses.replace(base, seats=seats), [session])

    def forget(self, g: Game) -> None:
        """A game ended: free its sessions and lobby place (it stays readable in the database)."""
        for s in g.sessions:
            if s is not None and s.game is g:
                s.game = None
        self.lobby.forget(g)

    def game_ended(self, g: Game) -> None:
        self.games.pop(g.id, None)
        result = GameResult(g.id, g.config, g.config.seats, g.participants, g.status, g.reason, g.step, g.score)
        for hook in self.end_hooks:
            asyncio.ensure_future(self._call_hook(hook, result))

    async def _call_hook(self, hook, result: GameResult) -> None:
        try:
            r = hook(result)
            if inspect.isawaitable(r):
                await r
        except Exception:
            log.exception("a game-end hook failed for game %s", result.game)

    # ----------------------------------------------------------------------------------- connections
    def welcome(self, g: Game, seat: int, now: float) -> dict:
        seats = []
        for i, s in enumerate(g.config.seats):
            if s == HUMAN:
                seats.append({"kind": HUMAN, "you": i == seat})
            elif g.config.partner_label is not None:  # blinded: the label only
                seats.append({"you": False, "kind": "agent", "name": g.config.partner_label,
                              "description": g.config.partner_label, "layout": g.config.layout})
            else:
                seats.append({"you": False} | self.partners[s].public())
        return {"type": "welcome", "game": g.id, "seat": seat, "layout": {"name": g.config.layout, "grid": g.grid},
                "cook_time": g.config.cook_time, "steps": g.config.steps, "tick_hz": g.config.tick_hz,
                "seats": seats, "step": g.step, "score": g.score,
                "state": json.loads(g.state_text) if g.state_text else None,
                "recorded": g.config.record} | {"status": g.status_message(now)}

    async def attach(self, conn: Connection, session: Session) -> None:
        g, seat = session.game, session.seat
        now = asyncio.get_running_loop().time()
        old = g.conns[seat]
        if old is not None and old is not conn:
            old.send_json({"type": "error", "code": "replaced", "message": "this seat was opened elsewhere"})
            asyncio.ensure_future(old.close(4409, "replaced by a new connection"))
        conn.session, conn.game, conn.seat = session, g, seat
        g.conns[seat] = conn
        self.recorder.log_event("connect", f"seat {seat}", g.id, session.participant)
        conn.send_json(self.welcome(g, seat, now))
        if all(g.conns[i] is not None for i in g.human_seats if g.sessions[i] is not None):
            g.unattended_since = None  # everyone seated is here (a lobby seat still open waits without a clock)
        if g.connected:
            if g.status == "waiting":
                g.status, g.start_at = "countdown", now + g.config.countdown_s
                g.broadcast(json.dumps(g.status_message(now)))
            elif g.status == "paused":
                g.status = "playing"
                g.loop.paused.discard(g)
                g.loop.arena.active[g.slot] = True
                g.broadcast(json.dumps(g.status_message(now)))
                self.recorder.log_event("resume", "", g.id, session.participant)

    def detach(self, conn: Connection) -> None:
        g, seat = conn.game, conn.seat
        if g is None or g.conns[seat] is not conn:
            return
        g.conns[seat] = None
        now = asyncio.get_running_loop().time()
        self.recorder.log_event("disconnect", f"seat {seat} at step {g.step}", g.id,
                                conn.session.participant if conn.session else None)
        if g.status not in LIVE:
            return
        if g.unattended_since is None:
            g.unattended_since = now
        if g.status == "countdown":
            g.status, g.start_at = "waiting", None
        elif g.status == "playing":
            policy = g.config.on_disconnect
            if policy == "end":
                g.loop.request_end(g, "aborted", "disconnected")
            elif policy == "pause":
                g.status = "paused"
                g.loop.arena.active[g.slot] = False
                g.loop.paused.add(g)
            else:
                g.unattended_since = None  # "continue": the seat plays STAY until the end
        g.broadcast(json.dumps(g.status_message(now)))

    async def handle_websocket(self, ws) -> None:
        """The whole life of one websocket (:func:`jaxcook.web.transport.handle_websocket`)."""
        await handle_websocket(self, ws)

    # ----------------------------------------------------------------------------------------- views
    def menu(self) -> dict:
        d = self.game_defaults
        return {"partners": [p.public() for p in self.config.partners], "layouts": list(self.layouts),
                "human": True, "open_play": self.config.open_play, "steps": d.steps, "tick_hz": d.tick_hz,
                "seconds": round(d.seconds, 1)}

    @staticmethod
    def palette() -> dict:
        return {"colors": {k: list(v) for k, v in COLORS.items()}, "players": [list(c) for c in PLAYER_COLORS]}

    def stats(self) -> dict:
        """Live counters and recent tick timings (for the admin view and the benchmark)."""
        out = {"games": {s: sum(g.status == s for g in self.games.values()) for s in LIVE},
               "messages_in": self.messages_in, "messages_out": self.messages_out,
               "rejected": dict(self.rejected), "compiled": sorted(self.engine.warmed),
               "compile_seconds": self.engine.compile_seconds, "loops": {}}
        for hz, tl in self.loops.items():
            lat = np.asarray(tl.lateness, np.float64)
            tm = np.asarray(tl.timings, np.float64).reshape(-1, 5)
            out["loops"][str(hz)] = {
                "ticks": tl.ticks, "missed": tl.missed, "live": tl.arena.live, "capacity": tl.arena.capacity,
                "lateness_ms": {q: float(np.percentile(lat, p) * 1e3) if lat.size else None
                                for q, p in (("p50", 50), ("p99", 99), ("max", 100))},
                "step_ms_p50": float(np.median(tm[:, 1]) * 1e3) if tm.size else None,
                "commit_ms_p50": float(np.median(tm[:, 2]) * 1e3) if tm.size else None,
                "send_ms_p50": float(np.median(tm[:, 3]) * 1e3) if tm.size else None,
                "tick_ms_p50": float(np.median(tm[:, 4]) * 1e3) if tm.size else None,
                "tick_ms_p99": float(np.percentile(tm[:, 4], 99) * 1e3) if tm.size else None,
                "tick_ms_max": float(tm[:, 4].max() * 1e3) if tm.size else None,
                "step_ms_p99": float(np.percentile(tm[:, 1], 99) * 1e3) if tm.size else None,
                "commit_ms_p99": float(np.percentile(tm[:, 2], 99) * 1e3) if tm.size else None}
        out["gc"] = self.collector.stats()
        return out

    def reset_stats(self) -> None:
        self.collector.reset()
        for tl in self.loops.values():
            tl.lateness.clear()
            tl.timings.clear()
            tl.missed = 0
        self.messages_in = self.messages_out = 0


def default_db(path: str | Path | None) -> Path:
    return Path(path) if path else Path("runs/play/games.sqlite")
