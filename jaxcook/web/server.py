"""The play server's live side: participants, sessions, the lobby, games, connections and the tick loops.

:class:`PlayServer` is what a study builds on (``jaxcook.study``): it creates participants and sessions
(each session holds an unguessable token that binds one browser to one seat of one game), starts games
configured by the caller (:class:`~jaxcook.web.games.GameConfig`: layout, seats, length, tick rate), pairs
two people in a lobby for human-human games, and calls the hooks in :attr:`PlayServer.end_hooks` when a game
ends (after its last tick is committed).

One :class:`TickLoop` per tick rate runs as a background task (started in the app's lifespan). Each tick:
admit games whose countdown ended, take every seat's latest key (STAY if none), run the jitted tick for the
whole batch off the event loop, then commit the tick to SQLite (one transaction for all games), then
broadcast the new states. Nothing in a tick waits on a client: each connection has its own sender task and a
queue in which a newer state replaces an unsent older one, so a slow browser only skips frames.

Everything that changes the batch (adding, pausing, removing games) happens on the event loop between jitted
calls; the call itself gets copies of its inputs.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import dataclasses
import gc
import inspect
import itertools
import json
import logging
import math
import secrets
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from jaxcook.env.render import COLORS, PLAYER_COLORS
from jaxcook.web.codec import BatchEncoder, encode_states
from jaxcook.web.games import DEFAULT_BUCKETS, Arena, GameConfig, GameConfigError, TickEngine
from jaxcook.web.messages import Hello, Key, MessageError, Ping, PlayRequest, parse_client_message
from jaxcook.web.partners import HUMAN, Partner
from jaxcook.web.storage import Recorder

log = logging.getLogger("jaxcook.web")

LIVE = ("waiting", "countdown", "playing", "paused")
HELLO_TIMEOUT_S = 10.0
#: a connection whose unsent messages pile up past this is too slow: it is closed (it can reconnect)
MAX_QUEUED = 256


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


@dataclasses.dataclass
class Session:
    """A browser's credential: the token binds it to a participant and to at most one live game."""

    token: str
    participant: int
    id: int = 0
    game: Game | None = None
    seat: int | None = None
    games: list[int] = dataclasses.field(default_factory=list)  # every game it played (for its replays)
    may_replay: bool = True  # False: its games' replays are the admin's only (a blinded study's sessions)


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


class Connection:
    """One websocket: its own sender task (a slow client never holds up a tick), a key-rate token bucket,
    and counts of what it sent that was refused."""

    def __init__(self, ws, server: PlayServer):
        self.ws = ws
        self.server = server
        self.session: Session | None = None
        self.game: Game | None = None
        self.seat: int | None = None
        self.queue: collections.deque = collections.deque()
        self.wake = asyncio.Event()
        self.closed = False
        self.sender: asyncio.Task | None = None
        self.tokens = server.config.key_burst
        self.refilled = time.monotonic()
        self.rejected: collections.Counter = collections.Counter()
        self.received = 0
        #: (code, reason) once the server decided to close this connection from its receive side: the handler
        #: stops reading, sends what is queued (the refusals) and then a real close frame
        self.closing: tuple[int, str] | None = None

    def push(self, text: str, state: bool = False) -> None:
        """Queue a message; a state replaces an unsent state at the end of the queue (latest wins)."""
        if self.closed:
            return
        if state and self.queue and self.queue[-1][0]:
            self.queue[-1] = (True, text)
        else:
            self.queue.append((state, text))
        if len(self.queue) > MAX_QUEUED:
            self.closed = True
            self.queue.clear()
            asyncio.ensure_future(self._close(1008, "too slow: messages piled up"))
        self.wake.set()

    def send_json(self, obj: dict) -> None:
        self.push(json.dumps(obj, separators=(",", ":")))

    def start(self) -> None:
        self.sender = asyncio.ensure_future(self._send_loop())

    async def _send_loop(self) -> None:
        try:
            while not self.closed:
                await self.wake.wait()
                self.wake.clear()
                while self.queue and not self.closed:
                    _, text = self.queue.popleft()
                    await self.ws.send_text(text)
                    self.server.messages_out += 1
        except Exception:  # the socket went away: the receive side notices and detaches
            self.closed = True

    async def _close(self, code: int, reason: str) -> None:
        try:
            await self.ws.close(code=code, reason=reason[:120])
        except Exception:
            pass

    async def close(self, code: int = 1000, reason: str = "") -> None:
        """Send what is queued, then close."""
        if self.sender is not None and not self.sender.done():
            self.wake.set()
            for _ in range(50):
                if not self.queue:
                    break
                await asyncio.sleep(0.01)
        self.closed = True
        await self._close(code, reason)

    def stop(self) -> None:
        self.closed = True
        self.wake.set()
        if self.sender is not None:
            self.sender.cancel()

    def allow(self) -> bool:
        """Token bucket: ``key_rate`` messages per second, bursts of ``key_burst``."""
        now = time.monotonic()
        cfg = self.server.config
        self.tokens = min(cfg.key_burst, self.tokens + (now - self.refilled) * cfg.key_rate)
        self.refilled = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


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
        server, arena = self.server, self.arena
        self.ticks += 1
        started: list[Game] = []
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

        slots = np.nonzero(arena.active)[0]
        games = [arena.slots[slot] for slot in slots.tolist()]  # slots may move when the batch shrinks below
        rows, texts, step_s = [], [], 0.0
        if len(slots):
            inputs, kc, ks = arena.snapshot()
            out = await asyncio.get_running_loop().run_in_executor(server.executor, arena.run, inputs, kc, ks)
            step_s = out.seconds
            texts = self.encoder.encode(arena.state, slots)
            joint, sparse, shaped = out.joint.tolist(), out.sparse.tolist(), out.shaped.tolist()
            kc, ks = out.key_client.tolist(), out.key_server.tolist()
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

        ended, finished = [], []
        for g, status, reason in self.ending:
            g.status, g.reason = status, reason
            if g.slot is not None:
                arena.remove(g.slot)
                g.slot = None
            self.pending.discard(g)
            self.paused.discard(g)
            server.forget(g)
            finished.append(g)
            if g.config.record:
                ended.append((status, wall, g.step, g.score, reason, g.state_text or None, g.id))
        self.ending = []
        first_row = {id(g): i for i, g in enumerate(g for g in games if g.config.record)}
        begun = [(wall, g.id, first_row[id(g)]) for g in started if g.config.record and id(g) in first_row]
        commit_s = await server.recorder.write_tick(rows, ended, begun) if (rows or ended or begun) else 0.0
        t2 = time.perf_counter()
        for g in started:
            g.broadcast(json.dumps(g.status_message(now)))
        if len(slots):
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
        self.sessions: dict[str, Session] = {}
        self.games: dict[int, Game] = {}
        self.lobby: dict[tuple, Game] = {}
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
        self.rejected: collections.Counter = collections.Counter()
        self.started = False
        self._warmer: concurrent.futures.Future | None = None
        self.log = log.info
        self.gc_count, self.gc_seconds, self.gc_max, self._gc_t0 = 0, 0.0, 0.0, 0.0
        self._gc_threshold: tuple | None = None
        self._last_full_gc = 0.0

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
        gc.collect()
        gc.freeze()  # what exists now lives as long as the server: the collector need not walk it each tick
        gc.callbacks.append(self._gc_timer)
        if self.config.full_gc_s is not None:
            self._gc_threshold = gc.get_threshold()
            gc.set_threshold(self._gc_threshold[0], self._gc_threshold[1], 1_000_000)  # no automatic full pass
            self._last_full_gc = time.monotonic()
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
        if self._gc_timer in gc.callbacks:
            gc.callbacks.remove(self._gc_timer)
        if self._gc_threshold is not None:
            gc.set_threshold(*self._gc_threshold)
            self._gc_threshold = None
        gc.unfreeze()  # hand the process's collector back as it was

    def maybe_full_gc(self) -> None:
        """The collector's full pass, right after a tick, every ``full_gc_s`` seconds, then a freeze: the next
        pass walks only what was born since, so its pause scales with the churn, not with the number of open
        connections. When no game is live everything is unfrozen and collected (cyclic garbage among frozen
        objects waits for such an idle moment)."""
        if self._gc_threshold is None or time.monotonic() - self._last_full_gc < self.config.full_gc_s:
            return
        if not any(g.status in ("countdown", "playing", "paused") for g in self.games.values()):
            gc.unfreeze()
        gc.collect()
        gc.freeze()
        self._last_full_gc = time.monotonic()

    def _gc_timer(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        else:
            dt = time.perf_counter() - self._gc_t0
            self.gc_count += 1
            self.gc_seconds += dt
            self.gc_max = max(self.gc_max, dt)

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
        token = secrets.token_urlsafe(24)
        s = Session(token=token, participant=participant, may_replay=may_replay)
        s.id = await self.recorder.new_session(participant, token)
        self.sessions[token] = s
        return s

    def session(self, token: str | None) -> Session | None:
        if not token:
            return None
        s = self.sessions.get(token)
        return s if s is not None and secrets.compare_digest(s.token, token) else None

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
            g = self.lobby.get(key)
            if g is not None and g.status == "waiting" and g.sessions[1] is None:
                del self.lobby[key]
                self._seat(g, 1, session)
                if g.config.record:
                    await self.recorder.set_participants(g.id, g.participants)
                return session, g
            g = await self.create_game(dataclasses.replace(base, seats=(HUMAN, HUMAN)), [session, None])
            self.lobby[key] = g
            return session, g
        seats = (HUMAN, req.partner) if self.config.human_seat == 0 else (req.partner, HUMAN)
        return session, await self.create_game(dataclasses.replace(base, seats=seats), [session])

    def forget(self, g: Game) -> None:
        """A game ended: free its sessions and lobby place (it stays readable in the database)."""
        for s in g.sessions:
            if s is not None and s.game is g:
                s.game = None
        for k, v in list(self.lobby.items()):
            if v is g:
                del self.lobby[k]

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

    def reject(self, conn: Connection, code: str, message: str) -> None:
        """Count, log (rate-limited) and answer (the first few) a refused message; close after too many."""
        conn.rejected[code] += 1
        self.rejected[code] += 1
        n = conn.rejected[code]
        total = sum(conn.rejected.values())
        if n <= 3 or n % 100 == 0:
            gid = conn.game.id if conn.game else None
            pid = conn.session.participant if conn.session else None
            log.warning("rejected message (%s, #%d) from game %s seat %s: %s", code, n, gid, conn.seat, message)
            self.recorder.log_event("rejected", f"{code} #{n}: {message}", gid, pid)
        if n <= 3:
            conn.send_json({"type": "error", "code": code, "message": message})
        if total > self.config.max_rejected and conn.closing is None:
            conn.closing = (1008, f"too many refused messages ({code})")

    def on_message(self, conn: Connection, text: str | bytes) -> None:
        self.messages_in += 1
        conn.received += 1
        if not conn.allow():
            self.reject(conn, "rate_limited", f"more than {self.config.key_rate:g} messages per second")
            return
        try:
            msg = parse_client_message(text)
        except MessageError as e:
            self.reject(conn, e.code, str(e))
            return
        if isinstance(msg, Key):
            g = conn.game
            if g is not None and g.status == "playing" and g.slot is not None:
                g.loop.arena.set_key(g.slot, conn.seat, msg.action, msg.client_time, time.time())
        elif isinstance(msg, Ping):
            conn.send_json({"type": "pong", "id": msg.id, "server_time": time.time()})
        elif isinstance(msg, Hello):
            self.reject(conn, "already_bound", "this connection already has a session")

    async def handle_websocket(self, ws) -> None:
        """The whole life of one websocket: hello (token), then keys until it closes."""
        await ws.accept()
        conn = Connection(ws, self)
        conn.start()
        try:
            try:
                first = await asyncio.wait_for(ws.receive(), HELLO_TIMEOUT_S)
            except asyncio.TimeoutError:
                await conn.close(4408, "no hello")
                return
            if first.get("type") == "websocket.disconnect":
                return
            try:
                msg = parse_client_message(first.get("text") if first.get("text") is not None else first.get("bytes"))
                if not isinstance(msg, Hello):
                    raise MessageError("expected_hello", "the first message must be a hello with the session token")
            except MessageError as e:
                self.reject(conn, e.code, str(e))
                await conn.close(4400, e.code)
                return
            session = self.session(msg.token)
            if session is None:
                self.reject(conn, "unknown_token", "unknown session token")
                await conn.close(4401, "unknown session token")
                return
            if session.game is None or session.game.status not in LIVE:
                conn.send_json({"type": "error", "code": "no_game", "message": "this session has no live game"})
                await conn.close(4404, "no live game")
                return
            await self.attach(conn, session)
            while True:
                m = await ws.receive()
                if m.get("type") == "websocket.disconnect":
                    break
                self.on_message(conn, m.get("text") if m.get("text") is not None else m.get("bytes", b""))
                if conn.closing is not None:  # flooding or misbehaving: a real 1008 frame, not a dropped socket
                    await conn.close(*conn.closing)
                    break
                if conn.closed:
                    break
        except Exception as e:  # a broken socket is the client's problem, never the server's
            if type(e).__name__ not in ("WebSocketDisconnect", "ClientDisconnected", "ConnectionClosed"):
                log.debug("websocket ended: %r", e)
        finally:
            self.detach(conn)
            conn.stop()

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
                "step_ms_p99": float(np.percentile(tm[:, 1], 99) * 1e3) if tm.size else None,
                "commit_ms_p99": float(np.percentile(tm[:, 2], 99) * 1e3) if tm.size else None}
        out["gc"] = {"collections": self.gc_count, "seconds": round(self.gc_seconds, 4),
                     "max_ms": round(self.gc_max * 1e3, 2)}
        return out

    def reset_stats(self) -> None:
        self.gc_count, self.gc_seconds, self.gc_max = 0, 0.0, 0.0
        for tl in self.loops.values():
            tl.lateness.clear()
            tl.timings.clear()
            tl.missed = 0
        self.messages_in = self.messages_out = 0


def default_db(path: str | Path | None) -> Path:
    return Path(path) if path else Path("runs/play/games.sqlite")
