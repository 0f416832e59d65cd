"""The play server's outbox (``jaxcook.web.transport.Outbox``): every connection's queue sent by one task, a
slice of connections at a time, so a tick due during 1,000 sends waits for a slice, not for all of them; a send
that has to wait for its client finishes on its own while everyone else's go out."""

from __future__ import annotations

import asyncio
import time

from jaxcook.web.transport import Connection, Outbox


class _Server:
    def __init__(self):
        self.config = type("C", (), {"key_burst": 30.0})()
        self.messages_out = 0
        self.outbox = Outbox()


class _Socket:
    """A websocket whose send costs ``cost`` seconds of the event loop's time (a write and its framing), or
    waits for ``gate`` (a client whose socket buffer is full)."""

    def __init__(self, cost: float = 0.0, gate: asyncio.Future | None = None):
        self.cost, self.gate, self.sent = cost, gate, []

    async def send_text(self, text: str) -> None:
        if self.gate is not None and not self.gate.done():
            await self.gate
        if self.cost:
            time.sleep(self.cost)
        self.sent.append(text)

    async def close(self, code: int = 1000, reason: str = "") -> None:
        self.sent.append(("close", code))


def test_a_tick_due_during_many_sends_waits_for_a_slice_not_for_all():
    """400 sends of 1 ms each (0.4 s of writes, as 1,000 sockets on a busy core): a timer due 20 ms in runs
    within two slices (32 sends each), not after every send (a task per connection, all ready at once, ran
    them all in one pass of the event loop before the timer)."""

    async def run():
        server = _Server()
        conns = [Connection(_Socket(cost=0.001), server) for _ in range(400)]
        loop = asyncio.get_running_loop()
        fired = loop.create_future()
        due = loop.time() + 0.02
        loop.call_at(due, lambda: fired.set_result(loop.time()))
        t0 = loop.time()
        for i, c in enumerate(conns):
            c.push(f'{{"type":"state","i":{i}}}', state=True)
        late = await fired - due
        while server.messages_out < len(conns):
            await asyncio.sleep(0.001)
        sending = loop.time() - t0
        server.outbox.stop()
        return late, sending, conns, server.messages_out

    late, sending, conns, out = asyncio.run(run())
    assert out == 400 and all(c.ws.sent == [f'{{"type":"state","i":{i}}}'] for i, c in enumerate(conns))
    # two slices of 13 are 15% of the sends (however slow the machine makes each); all of them, 100%
    assert late < 0.35 * sending, f"the timer ran {late * 1e3:.0f} ms late behind {sending * 1e3:.0f} ms of sends"


def test_a_client_that_cannot_take_more_holds_up_only_itself():
    """One socket's send waits (its buffer is full): the others' messages go out at once; its own wait behind
    it in order, and all of them go once it drains."""

    async def run():
        server = _Server()
        gate = asyncio.get_running_loop().create_future()
        slow = Connection(_Socket(gate=gate), server)
        fast = [Connection(_Socket(), server) for _ in range(5)]
        for k in range(3):
            slow.push(f"control {k}")
            for c in fast:
                c.push(f"control {k}")
        await asyncio.sleep(0.05)
        before = (list(slow.ws.sent), [list(c.ws.sent) for c in fast], len(slow.queue), slow.slow is not None)
        gate.set_result(None)
        await asyncio.sleep(0.05)
        after = (list(slow.ws.sent), slow.slow, server.messages_out)
        server.outbox.stop()
        return before, after

    (slow_sent, fast_sent, queued, waiting), (slow_after, slow_task, out) = asyncio.run(run())
    assert slow_sent == [] and waiting and queued == 2  # its first send waits, the other two queue behind it
    assert fast_sent == [[f"control {k}" for k in range(3)]] * 5
    assert slow_after == [f"control {k}" for k in range(3)] and slow_task is None and out == 18


def test_a_closing_connection_sends_what_is_queued_first():
    """``close`` lets the outbox send what is queued (a game's "over") before the close frame."""

    async def run():
        server = _Server()
        conn = Connection(_Socket(), server)
        conn.push('{"type":"over"}')
        await conn.close(1012, "server stopped")
        server.outbox.stop()
        return conn.ws.sent

    assert asyncio.run(run()) == ['{"type":"over"}', ("close", 1012)]
