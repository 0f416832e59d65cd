"""The play server's paced garbage collector: no full pass while games are live (a freeze instead), the full pass
when idle or when the frozen objects grew past the guard, and the process's collector handed back at stop."""

import gc
import weakref

import pytest

from jaxcook.web.collector import CollectorPacer


class Node:
    pass


def held_cycle() -> tuple[list, weakref.ref]:
    """A reference cycle kept alive by the returned holder (drop the holder: cyclic garbage)."""
    a, b = Node(), Node()
    a.other, b.other = b, a
    return [a], weakref.ref(a)


@pytest.fixture
def pacer_run():
    pacers = []

    def make(**kw):
        pacer = CollectorPacer(1e-9, **kw)
        pacer.start()
        pacers.append(pacer)
        return pacer

    before = gc.get_threshold()
    generations = []

    def record(phase, info):
        if phase == "start":
            generations.append(info["generation"])

    gc.callbacks.append(record)
    try:
        yield make, generations
    finally:
        gc.callbacks.remove(record)
        for pacer in pacers:
            pacer.stop()
        assert gc.get_threshold() == before and gc.get_freeze_count() == 0  # handed back as it was


def test_live_passes_freeze_without_walking_the_old_generation_and_the_full_pass_comes_when_idle_or_past_the_guard(
        pacer_run):
    """One pacer (each start and full pass walks the whole test process: a few seconds here)."""
    make, generations = pacer_run
    pacer = make()
    pacer.full_gc_s = 3600.0
    pacer.after_tick(idle=True)  # the first period has not passed: nothing
    assert pacer.stats()["passes"] == 0
    pacer.full_gc_s = 1e-9
    holder, ref = held_cycle()
    frozen = gc.get_freeze_count()
    generations.clear()
    pacer.after_tick(idle=False)
    assert generations and max(generations) <= 1  # a young pass only: no full pass while a game is live
    assert gc.get_freeze_count() > frozen  # the survivors were frozen (the cycle among them)
    assert pacer.full_passes == 0
    del holder  # now cyclic garbage among the frozen objects
    pacer.after_tick(idle=False)
    assert ref() is not None  # waits for the full pass
    generations.clear()
    pacer.after_tick(idle=True)  # nothing live: everything unfrozen and collected
    assert 2 in generations and ref() is None
    assert pacer.full_passes == 1 and pacer.stats()["full_passes"] == 1 and pacer.stats()["passes"] == 3
    # a server that is never idle: the guard's full pass once the frozen objects grew past it
    pacer.max_frozen_growth = 50
    holder, ref = held_cycle()
    keep = [Node() for _ in range(100)]  # more than the guard's growth, frozen by the next live pass
    pacer.after_tick(idle=False)
    assert pacer.full_passes == 1
    del holder
    pacer.after_tick(idle=False)  # 100+ objects frozen since the last full pass: the guard's full pass
    assert pacer.full_passes == 2 and ref() is None
    pacer.after_tick(idle=False)  # the growth is counted from that pass again
    assert pacer.full_passes == 2
    del keep
    pacer.reset()
    assert pacer.stats()["passes"] == pacer.stats()["full_passes"] == 0


def test_bad_guard_is_refused():
    with pytest.raises(ValueError, match="max_frozen_growth"):
        CollectorPacer(60.0, max_frozen_growth=0)
