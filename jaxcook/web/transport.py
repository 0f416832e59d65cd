"""The websocket transport: one :class:`Connection` per browser (a latest-wins queue, a key-rate token
bucket), one :class:`Outbox` that sends every connection's queue, and the life of a socket
(:func:`handle_websocket`: a hello with the session token, then keys until it closes), every message parsed at
the edge (:mod:`jaxcook.web.messages`).

``server`` below is the :class:`~jaxcook.web.server.PlayServer` the socket came to: its sessions, its games
(:meth:`~jaxcook.web.server.PlayServer.attach` / ``detach`` seat and unseat a connection), its counters.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import time
import types

from jaxcook.web.messages import Hello, Key, MessageError, Ping, parse_client_message

log = logging.getLogger("jaxcook.web")

#: the statuses of a game that has not ended
LIVE = ("waiting", "countdown", "playing", "paused")
HELLO_TIMEOUT_S = 10.0
#: a connection whose unsent messages pile up past this is too slow: it is closed (it can reconnect)
MAX_QUEUED = 256


class Outbox:
    """Every connection's unsent messages, sent by one task in slices of :attr:`SLICE` connections with a
    yield to the event loop between slices: 1,000 games' states after a tick are 1,000 socket writes, and a tick
    due meanwhile (or a key that arrives) waits for one slice, not for all of them.

    A send that would wait (the client reads slowly and its socket's buffer is full) finishes in a task of that
    connection's own, so nobody else's messages wait for it. One task and one wake-up for all the connections,
    where a task per connection cost a task switch per message (a quarter of the send path at 1,000 games)."""

    #: connections flushed between two yields to the event loop (under 1 ms: a send took ~13 us in a profile at
    #: 1,000 games)
    SLICE = 32

    def __init__(self):
        self.dirty: dict[Connection, None] = {}  # an ordered set: the connections with something queued
        self.wake = asyncio.Event()
        self.task: asyncio.Task | None = None

    def mark(self, conn: Connection) -> None:
        self.dirty[conn] = None
        if self.task is None:
            self.task = asyncio.ensure_future(self._run())
        self.wake.set()

    async def _run(self) -> None:
        while True:
            await self.wake.wait()
            self.wake.clear()
            while self.dirty:
                conns = list(self.dirty)
                self.dirty.clear()
                for i in range(0, len(conns), self.SLICE):
                    for conn in conns[i:i + self.SLICE]:
                        try:
                            conn.flush()
                        except Exception:  # a bug in one connection's send must not stop everyone's
                            log.exception("sending to a connection failed")
                            conn.closed = True
                    await asyncio.sleep(0)

    def stop(self) -> None:
        if self.task is not None:
            self.task.cancel()
            self.task = None


@types.coroutine
def _resume(coro, waiting):
    """Await the rest of ``coro``, a coroutine stepped once by hand that suspended on ``waiting`` (what
    Python 3.12's eager tasks do: run a coroutine synchronously until it first has to wait)."""
    try:
        yield waiting
    except BaseException:  # cancelled while it waited (the connection closed)
        coro.close()
        raise
    return (yield from coro)


class Connection:
    """One websocket: a latest-wins queue sent by the server's :class:`Outbox` (a slow client never holds up
    a tick or anyone else), a key-rate token bucket, and counts of what it sent that was refused."""

    def __init__(self, ws, server):
        self.ws = ws
        self.server = server
        self.session = None  # Session
        self.game = None  # Game
        self.seat: int | None = None
        self.queue: collections.deque = collections.deque()
        self.closed = False
        #: the send that had to wait for the client, finishing in a task of its own; the queue waits behind it
        self.slow: asyncio.Task | None = None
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
            return  # already marked: the outbox has not sent the state this one replaces
        self.queue.append((state, text))
        if len(self.queue) > MAX_QUEUED:
            self.closed = True
            self.queue.clear()
            asyncio.ensure_future(self._close(1008, "too slow: messages piled up"))
            return
        self.server.outbox.mark(self)

    def send_json(self, obj: dict) -> None:
        self.push(json.dumps(obj, separators=(",", ":")))

    def flush(self) -> None:
        """Send what is queued, each send run to its end here unless it has to wait for the client: then that
        send finishes in :attr:`slow` and the rest of the queue waits for it."""
        while self.queue and not self.closed and self.slow is None:
            _, text = self.queue.popleft()
            coro = self.ws.send_text(text)
            try:
                waiting = coro.send(None)
            except StopIteration:
                self.server.messages_out += 1
                continue
            except Exception:  # the socket went away: the receive side notices and detaches
                self.closed = True
                return
            self.slow = asyncio.ensure_future(self._finish(coro, waiting))

    async def _finish(self, coro, waiting) -> None:
        try:
            await _resume(coro, waiting)
        except asyncio.CancelledError:
            raise
        except Exception:
            self.closed = True
            return
        finally:
            self.slow = None
        self.server.messages_out += 1
        self.flush()

    async def _close(self, code: int, reason: str) -> None:
        try:
            await self.ws.close(code=code, reason=reason[:120])
        except Exception:
            pass

    async def close(self, code: int = 1000, reason: str = "") -> None:
        """Send what is queued (half a second at most), then close."""
        for _ in range(50):
            if self.closed or not (self.queue or self.slow is not None):
                break
            await asyncio.sleep(0.01)
        self.closed = True
        await self._close(code, reason)

    def stop(self) -> None:
        self.closed = True
        if self.slow is not None:
            self.slow.cancel()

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


def reject(server, conn: Connection, code: str, message: str) -> None:
    """Count, log (rate-limited) and answer (the first few) a refused message; close after too many."""
    conn.rejected[code] += 1
    server.rejected[code] += 1
    n = conn.rejected[code]
    total = sum(conn.rejected.values())
    if n <= 3 or n % 100 == 0:
        gid = conn.game.id if conn.game else None
        pid = conn.session.participant if conn.session else None
        log.warning("rejected message (%s, #%d) from game %s seat %s: %s", code, n, gid, conn.seat, message)
        server.recorder.log_event("rejected", f"{code} #{n}: {message}", gid, pid)
    if n <= 3:
        conn.send_json({"type": "error", "code": code, "message": message})
    if total > server.config.max_rejected and conn.closing is None:
        conn.closing = (1008, f"too many refused messages ({code})")


def on_message(server, conn: Connection, text: str | bytes) -> None:
    server.messages_in += 1
    conn.received += 1
    if not conn.allow():
        reject(server, conn, "rate_limited", f"more than {server.config.key_rate:g} messages per second")
        return
    try:
        msg = parse_client_message(text)
    except MessageError as e:
        reject(server, conn, e.code, str(e))
        return
    if isinstance(msg, Key):
        g = conn.game
        if g is not None and g.status == "playing" and g.slot is not None:
            g.loop.arena.set_key(g.slot, conn.seat, msg.action, msg.client_time, time.time())
    elif isinstance(msg, Ping):
        conn.send_json({"type": "pong", "id": msg.id, "server_time": time.time()})
    elif isinstance(msg, Hello):
        reject(server, conn, "already_bound", "this connection already has a session")


async def handle_websocket(server, ws) -> None:
    """The whole life of one websocket: hello (token), then keys until it closes."""
    await ws.accept()
    conn = Connection(ws, server)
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
            reject(server, conn, e.code, str(e))
            await conn.close(4400, e.code)
            return
        session = server.session(msg.token)
        if session is None:
            reject(server, conn, "unknown_token", "unknown session token")
            await conn.close(4401, "unknown session token")
            return
        if session.game is None or session.game.status not in LIVE:
            conn.send_json({"type": "error", "code": "no_game", "message": "this session has no live game"})
            await conn.close(4404, "no live game")
            return
        await server.attach(conn, session)
        while True:
            m = await ws.receive()
            if m.get("type") == "websocket.disconnect":
                break
            on_message(server, conn, m.get("text") if m.get("text") is not None else m.get("bytes", b""))
            if conn.closing is not None:  # flooding or misbehaving: a real 1008 frame, not a dropped socket
                await conn.close(*conn.closing)
                break
            if conn.closed:
                break
    except Exception as e:  # a broken socket is the client's problem, never the server's
        if type(e).__name__ not in ("WebSocketDisconnect", "ClientDisconnected", "ConnectionClosed"):
            log.debug("websocket ended: %r", e)
    finally:
        server.detach(conn)
        conn.stop()
