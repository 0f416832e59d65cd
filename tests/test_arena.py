"""The play server's batch (``jaxcook.web.games.Arena``) grows and shrinks between its compiled sizes while games
play: every live game keeps its state, params, partner memory and keys, and its next ticks are those it would
have played in a batch that never changed size; the new slots are empty; and nothing compiles (the resize runs
on the event loop, where a compile is a stall of every game)."""

from __future__ import annotations

import logging

import jax
import numpy as np
import pytest

from jaxcook.web.games import Arena, TickEngine
from jaxcook.web.partners import load_partner

LAYOUT = "cramped_room"


@pytest.fixture(scope="module")
def engine():
    eng = TickEngine([load_partner("random", "bot")], [LAYOUT], buckets=(4, 8))
    for b in eng.buckets:
        eng.warm(b)
    return eng


def tick(arena: Arena, keys: np.ndarray):
    arena.keys[: len(keys), 0] = keys
    out = arena.run(*arena.snapshot())
    return out.joint[: len(keys)].copy(), out.sparse[: len(keys)].copy()


def rows(arena: Arena, n: int):
    """The first ``n`` slots of everything the batch holds, on the host."""
    return jax.tree.map(lambda x: np.array(x)[:n], (arena.state, arena.params, arena.carries, arena.partner_id,
                                                      arena.ai_seat, arena.active))


def compiles(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "Compiling" in r.getMessage()]


def test_a_batch_grows_and_shrinks_under_live_games_without_compiling(engine, caplog):
    steady, moving = Arena(engine, 4), Arena(engine, 4)  # the same 4 games; one batch changes size under them
    for arena in (steady, moving):
        for g in range(4):
            arena.add(g, LAYOUT, "2019", 20, 400, "bot", 1)
    rng = np.random.default_rng(0)
    for _ in range(6):
        keys = rng.integers(0, 6, 4)
        tick(steady, keys), tick(moving, keys)
    before = rows(moving, 4)
    caplog.set_level(logging.WARNING)
    with jax.log_compiles():
        slot = moving.add("fifth", LAYOUT, "2019", 20, 400, "bot", 1)  # no free slot: grows to 8
        assert moving.capacity == 8 and slot == 4
        jax.tree.map(np.testing.assert_array_equal, rows(moving, 4), before)  # the live games untouched
        assert not moving.active[5:].any() and (moving.partner_id[5:] == -1).all()
        moving.remove(slot)  # back to 4 used slots: shrinks to 4
        assert moving.capacity == 4
        jax.tree.map(np.testing.assert_array_equal, rows(moving, 4), before)
    assert compiles(caplog) == [], compiles(caplog)
    # and the games go on as in the batch that never moved (the same size again: the random partner draws the
    # same actions)
    played = 0
    for _ in range(30):
        keys = rng.integers(0, 6, 4)
        a, b = tick(steady, keys), tick(moving, keys)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        played += int((a[0] != 4).sum())
    assert played  # the partner and the keys moved the players: the comparison compares something


def test_the_batch_shrinks_by_its_highest_game_not_by_how_many_play(engine):
    """A game ending below the highest one leaves the batch as it is (a hole, reused by the next game); once the
    highest ends, the batch shrinks to the bucket that holds the highest game still playing, holes and all."""
    arena = Arena(engine, 4)
    slots = [arena.add(f"g{i}", LAYOUT, "2019", 20, 400, "bot", 1) for i in range(5)]
    assert slots == [0, 1, 2, 3, 4] and arena.capacity == 8
    arena.remove(2)  # 4 games, the highest in slot 4: 4 slots cannot hold it
    assert arena.capacity == 8 and arena.slots[4] == "g4"
    arena.remove(4)  # the highest now in slot 3 (slot 2 a hole): fits in 4
    assert arena.capacity == 4 and arena.slots == ["g0", "g1", None, "g3"] and arena.active.tolist() == [
        True, True, False, True]
    assert arena.add("g5", LAYOUT, "2019", 20, 400, "bot", 1) == 2  # the hole is reused
