"""The batched, authoritative game engine: every live game of one tick rate advances in one jitted call.

A tick is one pure function over typed pytrees (:func:`make_tick`): for each partner policy, one batched
``act`` over the whole batch (its own games selected afterwards), then one vmapped
:func:`~jaxcook.env.dynamics.transition` for every game, mixed layouts padded to one shape as
:func:`~jaxcook.env.make_batched_params` does. AI partners thus cost one inference per partner per tick, not
one per game.

An :class:`Arena` holds the batch: the games' states on the host (numpy, so adding a game is a row write),
their params and the partners' carries on the device, and per slot the partner, the AI's seat and the latest
key of each human seat (STAY when none came: no queue of stale keys). Its capacity is padded to a bucket size
(:data:`DEFAULT_BUCKETS`), and each bucket is compiled once, ahead of use (:meth:`TickEngine.warm`), so games
coming and going never recompile anything.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.policy import observe_step
from jaxcook.agents.seats import observe_all, observers, seat_view
from jaxcook.env import EnvSpec, transition
from jaxcook.env.dynamics import empty_state
from jaxcook.env.layouts import LayoutError, build_layout, canonical_name, layout_spec, layout_text, stack_layouts
from jaxcook.env.types import Action, EnvParams, State
from jaxcook.web.partners import HUMAN, Partner

#: batch capacities the tick is compiled for (a batch is padded up to the next one)
DEFAULT_BUCKETS = (8, 32, 128, 512, 1024)
#: the 2019 trials' rate: about 6.67 steps per second
DEFAULT_TICK_HZ = 6.67
DISCONNECT_POLICIES = ("pause", "continue", "end")


class GameConfigError(ValueError):
    """A game configuration the server cannot run; the message names the field."""


@dataclasses.dataclass(frozen=True)
class GameConfig:
    """One game, as its caller (the play page, a study) configures it.

    ``seats``: ``"human"`` or a partner's name, for seat 0 and seat 1 (human-AI or human-human). ``steps``:
    the game's length in ticks; ``tick_hz`` its rate (games of one rate share one batch). ``on_disconnect``:
    ``"pause"`` (the game stops until the seat comes back; after ``grace_s`` it ends), ``"continue"`` (the
    seat plays STAY) or ``"end"``. ``countdown_s``: seconds between everyone being connected and the first
    tick. ``record=False`` keeps the game out of the database (practice games). ``partner_label``: what the
    page is told of the AI partner instead of its name, kind and description (a blinded study's label).
    """

    layout: str = "cramped_room"
    seats: tuple[str, str] = (HUMAN, "scripted")
    steps: int = 400
    tick_hz: float = DEFAULT_TICK_HZ
    rules: str = "2019"
    cook_time: int = 20
    on_disconnect: str = "pause"
    grace_s: float = 30.0
    countdown_s: float = 3.0
    record: bool = True
    round_type: str = "main"
    partner_label: str | None = None

    def validate(self, partners: dict[str, Partner] | None = None, layouts: Sequence[str] | None = None
                 ) -> GameConfig:
        """Checked and normalised (canonical layout name, seats as a tuple); raises :class:`GameConfigError`."""
        try:
            layout = canonical_name(self.layout)
        except LayoutError as e:
            raise GameConfigError(f"layout: {e}") from None
        if layouts is not None and layout not in layouts:
            raise GameConfigError(f"layout {layout!r} is not served here; the server has {list(layouts)}")
        seats = tuple(self.seats)
        if len(seats) != 2:
            raise GameConfigError(f"seats: two seats, got {seats!r}")
        if HUMAN not in seats:
            raise GameConfigError(f"seats: at least one seat is {HUMAN!r}, got {seats!r}")
        for s in seats:
            if s != HUMAN and partners is not None and s not in partners:
                raise GameConfigError(f"seats: unknown partner {s!r}; the server has {sorted(partners)}")
        if not isinstance(self.steps, int) or not 1 <= self.steps <= 100_000:
            raise GameConfigError(f"steps must be an integer in 1..100000, got {self.steps!r}")
        if not (isinstance(self.tick_hz, (int, float)) and math.isfinite(self.tick_hz) and 0.1 <= self.tick_hz <= 100):
            raise GameConfigError(f"tick_hz must be in 0.1..100, got {self.tick_hz!r}")
        if self.rules not in ("2019", "interact"):
            raise GameConfigError(f"rules must be '2019' or 'interact', got {self.rules!r}")
        if not isinstance(self.cook_time, int) or not 1 <= self.cook_time <= 127:
            raise GameConfigError(f"cook_time must be an integer in 1..127, got {self.cook_time!r}")
        if self.on_disconnect not in DISCONNECT_POLICIES:
            raise GameConfigError(f"on_disconnect must be one of {DISCONNECT_POLICIES}, got {self.on_disconnect!r}")
        for name in ("grace_s", "countdown_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 3600):
                raise GameConfigError(f"{name} must be in 0..3600 seconds, got {v!r}")
        if self.partner_label is not None and not (isinstance(self.partner_label, str)
                                                   and 1 <= len(self.partner_label) <= 200):
            raise GameConfigError(f"partner_label must be a string of 1..200 characters, got {self.partner_label!r}")
        return dataclasses.replace(self, layout=layout, seats=seats, tick_hz=float(self.tick_hz))

    @property
    def seconds(self) -> float:
        return self.steps / self.tick_hz

    def to_json(self) -> dict:
        return dataclasses.asdict(self) | {"seats": list(self.seats)}


# ------------------------------------------------------------------------------------------ the pure tick

def _rows_where(mask: jax.Array, new, old):
    """Per-row select over pytrees with a leading batch axis."""
    return jax.tree.map(lambda n, o: jnp.where(mask.reshape(mask.shape + (1,) * (n.ndim - 1)), n, o), new, old)


def _act_per_game(policy, pp, obs, state, seat, carry, key, params):
    """``policy.act`` once per game (vmapped), so a policy that reads ``env_params`` sees each game's own."""
    keys = jax.random.split(key, seat.shape[0])

    def one(o, st, s, c, k, ep):
        lift = functools.partial(jax.tree.map, lambda x: x[None])
        a, c2 = policy.act(pp, None if o is None else o[None], lift(st), s[None], lift(c), k, ep)
        return a[0], jax.tree.map(lambda x: x[0], c2)

    return jax.vmap(one)(obs, state, seat, carry, keys, params)


def make_tick(policies: tuple, per_game: tuple[bool, ...]):
    """The tick as a pure function (jit it): ``tick(state, human, partner_id, ai_seat, params, partner_params,
    carries, fresh, active, counter, base_key) -> (next_state, joint, sparse, shaped, carries)``.

    Shapes over a batch of ``B`` slots: ``state``/``params`` batched pytrees; ``human`` int32 [B, 2] (the
    human seats' keys); ``partner_id`` int32 [B] (index into ``policies``, -1: no AI seat); ``ai_seat``
    int32 [B]; ``carries``: one per policy, each with leading axis B; ``fresh`` bool [B] (games starting:
    their carries are reset); ``active`` bool [B] (paused or empty slots keep state and carry). Outputs:
    ``joint`` int32 [B, 2] the actions applied, ``sparse``/``shaped`` float32 [B, 2] per player.
    """
    observe = observers(*policies)

    def tick(state, human, partner_id, ai_seat, params, partner_params, carries, fresh, active, counter, base_key):
        key = jax.random.fold_in(base_key, counter)
        obs = observe_all(observe, state, params, params_axis=0)
        ai_action = jnp.full(partner_id.shape, Action.STAY, jnp.int32)
        stepped = []
        for p, policy in enumerate(policies):
            carry = policy.reset(carries[p], fresh)
            o = None if policy.obs is None else seat_view(obs[policy.obs], ai_seat)
            kp = jax.random.fold_in(key, p)
            act = _act_per_game if per_game[p] else (lambda pol, *a: pol.act(*a))
            a, c2 = act(policy, partner_params[p], o, state, ai_seat, carry, kp, params)
            ai_action = jnp.where(partner_id == p, a.astype(jnp.int32), ai_action)
            stepped.append((carry, c2))
        is_ai = (partner_id >= 0)[:, None] & (jnp.arange(2)[None, :] == ai_seat[:, None])
        joint = jnp.where(is_ai, ai_action[:, None], human).astype(jnp.int32)
        # each partner's memory sees the joint action applied (the AA agent counts its partner's STAYs)
        new_carries = [_rows_where((partner_id == p) & active, observe_step(policy, c2, joint, ai_seat), carry)
                       for p, (policy, (carry, c2)) in enumerate(zip(policies, stepped))]
        nxt, info = jax.vmap(transition)(state, joint, params)
        nxt = _rows_where(active, nxt, state)
        return nxt, joint, info.sparse_by_player, info.shaped_by_player, tuple(new_carries)

    return tick


_TICKS: dict = {}
_TICKS_LOCK = threading.Lock()


def compiled_tick(policies: tuple, per_game: tuple[bool, ...]):
    """One jitted tick per tuple of policies, shared by every engine in the process (tests build many apps;
    each bucket compiles once)."""
    key = (policies, per_game)
    with _TICKS_LOCK:
        if key not in _TICKS:
            _TICKS[key] = jax.jit(make_tick(policies, per_game), donate_argnums=(6,))
        return _TICKS[key]


@functools.partial(jax.jit, donate_argnums=(0,))
def _set_row(params: EnvParams, slot: jax.Array, row: EnvParams) -> EnvParams:
    return jax.tree.map(lambda a, r: a.at[slot].set(r), params, row)


# -------------------------------------------------------------------------------------------- the engine

def _stack(trees):
    return jax.tree.map(lambda *xs: np.stack(xs), *trees)


class TickEngine:
    """The compiled tick for one server: its partners (in a fixed order) and its layouts padded to one shape."""

    def __init__(self, partners: Sequence[Partner], layouts: Sequence[str], buckets: Sequence[int] = DEFAULT_BUCKETS,
                 seed: int = 0):
        if not layouts:
            raise GameConfigError("a server needs at least one layout")
        self.layouts = tuple(dict.fromkeys(canonical_name(name) for name in layouts))
        self.partners = tuple(partners)
        self.partner_index = {p.name: i for i, p in enumerate(self.partners)}
        if len(self.partner_index) != len(self.partners):
            raise GameConfigError(f"two partners share a name: {[p.name for p in self.partners]}")
        buckets = tuple(sorted(set(int(b) for b in buckets)))
        if not buckets or buckets[0] < 1:
            raise GameConfigError(f"buckets must be positive batch sizes, got {buckets}")
        self.buckets = buckets
        built = [build_layout(layout_spec(name)) for name in self.layouts]
        self.grids = {name: layout_text(lay) for name, lay in zip(self.layouts, built)}
        self.table = stack_layouts(built)
        self.shape = tuple(self.table.terrain.shape[1:])
        self.terrains = {name: np.asarray(lay.terrain) for name, lay in zip(self.layouts, built)}
        self._check_grid_observations()
        self.fn = compiled_tick(tuple(p.policy for p in self.partners),
                                tuple(p.per_game_params for p in self.partners))
        self.partner_params = tuple(jax.device_put(p.params) for p in self.partners)
        self.base_key = jax.random.PRNGKey(seed)
        self._rows: dict = {}
        self.warmed: set[int] = set()
        self.compile_seconds: dict[int, float] = {}

    def _check_grid_observations(self) -> None:
        h, w = self.shape
        for p in self.partners:
            if p.obs is not None and p.obs.startswith("lossless") and p.layout is not None:
                spec = layout_spec(p.layout)
                th, tw = spec.height, spec.width
                if (th, tw) != (h, w):
                    raise GameConfigError(
                        f"partner {p.name!r} reads {p.obs} grids of its {th}x{tw} layout {p.layout}, but this "
                        f"server's layouts {list(self.layouts)} pad to {h}x{w}: serve layouts of one size "
                        "(e.g. only the partner's own), or use a featurized agent")

    def index(self, layout: str) -> int:
        return self.layouts.index(layout)

    def params_row(self, layout: str, rules: str, cook_time: int, horizon: int) -> EnvParams:
        """One game's (padded) params, cached: horizon = the game's length, so the observations' urgency
        plane and the agents' sense of time match it."""
        key = (layout, rules, cook_time, horizon)
        if key not in self._rows:
            lay = jax.tree.map(lambda x: x[self.index(layout)], self.table)
            self._rows[key] = EnvSpec(layout, rules, horizon, cook_time, obs=None).params(layout=lay)
        return self._rows[key]

    def start_state(self, layout: str) -> State:
        """A host (numpy) start state of ``layout`` on the padded grid."""
        key = ("start", layout)
        if key not in self._rows:
            p = self.params_row(layout, "2019", 20, 400)
            self._rows[key] = jax.tree.map(np.asarray, empty_state(p))
        return self._rows[key]

    def bucket_for(self, n: int) -> int | None:
        for b in self.buckets:
            if b >= n:
                return b
        return None

    def empty_batch(self, capacity: int):
        """(state, params, carries) of ``capacity`` empty slots (the first layout's), every leaf a fresh writable
        numpy array: the arena keeps the state on the host and puts params and carries on the device itself."""
        first = self.layouts[0]
        state = _stack([self.start_state(first)] * capacity)
        row = self.params_row(first, "2019", 20, 400)
        params = jax.tree.map(lambda x: np.broadcast_to(x, (capacity,) + np.shape(x)).copy(), row)
        carries = jax.tree.map(np.array, tuple(p.policy.init_carry(capacity) for p in self.partners))
        return state, params, carries

    def warm(self, capacity: int, log=None) -> float:
        """Compile (and run once) the tick and the row update for a batch of ``capacity``; returns seconds."""
        if capacity in self.warmed:
            return 0.0
        t0 = time.perf_counter()
        state, params, carries = self.empty_batch(capacity)
        params, carries = jax.device_put((params, carries))
        z = np.zeros(capacity, np.int32)
        out = self.fn(state, np.full((capacity, 2), Action.STAY, np.int32), z - 1, z, params, self.partner_params,
                      carries, np.zeros(capacity, bool), np.zeros(capacity, bool), np.uint32(0), self.base_key)
        jax.block_until_ready(out)
        params = _set_row(params, np.int32(0), self.params_row(self.layouts[0], "2019", 20, 400))
        jax.block_until_ready(params)
        dt = time.perf_counter() - t0
        self.warmed.add(capacity)
        self.compile_seconds[capacity] = dt
        if log:
            log(f"compiled the tick for {capacity} games in {dt:.1f}s")
        return dt


@dataclasses.dataclass
class TickOutput:
    """What one tick did, per slot of the batch (numpy)."""

    joint: np.ndarray  # int32 [B, 2]
    sparse: np.ndarray  # float32 [B, 2]
    shaped: np.ndarray  # float32 [B, 2]
    key_client: np.ndarray  # float64 [B, 2] the client clock of the key that counted (nan: none)
    key_server: np.ndarray  # float64 [B, 2] when the server received it (nan: none)
    seconds: float  # wall time of the jitted call


class Arena:
    """The batch of one tick rate: slots on the host and the device, grown and shrunk between buckets."""

    def __init__(self, engine: TickEngine, capacity: int | None = None):
        self.engine = engine
        self.capacity = 0
        self.counter = 0
        self.slots: list[Any] = []  # the game object in each slot (None: free)
        self._alloc(capacity or engine.buckets[0])

    # ----------------------------------------------------------------------------------- slot storage
    def _alloc(self, capacity: int) -> None:
        """Resize to ``capacity`` slots, keeping the first ``min(old, new)``. On the host, in numpy: an eager
        jax op here would compile for each pair of sizes on the event loop (0.5-1 s measured when a batch of
        1,000 games grew, every game's tick late), and the engine has warmed only the tick for each size."""
        state, params, carries = self.engine.empty_batch(capacity)
        n = min(self.capacity, capacity)
        if self.capacity:
            def keep(new, old):  # ``new`` is the fresh batch's own array: filled in place
                new[:n] = np.asarray(old)[:n]
                return new

            state, params, carries = jax.tree.map(keep, (state, params, carries),
                                                  (self.state, self.params, self.carries))
        self.state = state
        self.params, self.carries = jax.device_put((params, carries))

        def grow(old, fill, shape=(), dtype=None):
            out = np.full((capacity,) + shape, fill, dtype or old.dtype)
            if self.capacity:
                out[:n] = old[:n]
            return out

        z = np.zeros(0)
        self.partner_id = grow(getattr(self, "partner_id", z), -1, dtype=np.int32)
        self.ai_seat = grow(getattr(self, "ai_seat", z), 0, dtype=np.int32)
        self.active = grow(getattr(self, "active", z), False, dtype=bool)
        self.fresh = grow(getattr(self, "fresh", z), False, dtype=bool)
        self.keys = grow(getattr(self, "keys", np.zeros((0, 2))), Action.STAY, (2,), np.int32)
        self.key_client = grow(getattr(self, "key_client", np.zeros((0, 2))), np.nan, (2,), np.float64)
        self.key_server = grow(getattr(self, "key_server", np.zeros((0, 2))), np.nan, (2,), np.float64)
        self.slots = (self.slots[:n] + [None] * capacity)[:capacity]
        self.capacity = capacity

    @property
    def live(self) -> int:
        return sum(g is not None for g in self.slots)

    def free_slot(self) -> int | None:
        """The lowest free slot, growing the batch to the next compiled bucket if needed (None: full)."""
        for i, g in enumerate(self.slots):
            if g is None:
                return i
        bigger = self.engine.bucket_for(self.capacity + 1)
        if bigger is None or bigger not in self.engine.warmed:
            return None
        self._alloc(bigger)
        return self.free_slot()

    def add(self, game, layout: str, rules: str, cook_time: int, horizon: int, partner: str | None,
            ai_seat: int) -> int | None:
        """Put a game in a free slot with a fresh start state; returns the slot (None: no room yet)."""
        slot = self.free_slot()
        if slot is None:
            return None
        start = self.engine.start_state(layout)
        for name in State.__dataclass_fields__:
            getattr(self.state, name)[slot] = getattr(start, name)
        self.params = _set_row(self.params, np.int32(slot), self.engine.params_row(layout, rules, cook_time, horizon))
        self.partner_id[slot] = -1 if partner is None else self.engine.partner_index[partner]
        self.ai_seat[slot] = ai_seat
        self.active[slot] = True
        self.fresh[slot] = True
        self.keys[slot] = Action.STAY
        self.key_client[slot] = np.nan
        self.key_server[slot] = np.nan
        self.slots[slot] = game
        return slot

    def remove(self, slot: int) -> None:
        self.slots[slot] = None
        self.active[slot] = False
        self.partner_id[slot] = -1
        used = len(self.slots)  # one past the highest occupied slot: from the top down, so a removal below the
        while used and self.slots[used - 1] is None:  # highest game costs a step, not a scan of every slot
            used -= 1
        smaller = self.engine.bucket_for(max(used, 1))
        if smaller is not None and smaller < self.capacity and smaller in self.engine.warmed:
            self._alloc(smaller)

    def set_key(self, slot: int, seat: int, action: int, client_time: float | None, server_time: float) -> None:
        """The latest key of this tick for one seat (it replaces an earlier one: no queue)."""
        self.keys[slot, seat] = action
        self.key_client[slot, seat] = np.nan if client_time is None else client_time
        self.key_server[slot, seat] = server_time

    # --------------------------------------------------------------------------------------- the tick
    def take_keys(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This tick's keys (and their times); the next tick starts from STAY."""
        keys, kc, ks = self.keys.copy(), self.key_client.copy(), self.key_server.copy()
        self.keys[:] = Action.STAY
        self.key_client[:] = np.nan
        self.key_server[:] = np.nan
        return keys, kc, ks

    def snapshot(self) -> tuple:
        """The inputs of the next jitted call, copied on the event loop (the call runs on another thread);
        then this tick's keys are cleared (STAY) and the fresh flags dropped."""
        keys, kc, ks = self.take_keys()
        inputs = (self.state, keys, self.partner_id.copy(), self.ai_seat.copy(), self.fresh.copy(),
                  self.active.copy(), np.uint32(self.counter))
        self.fresh[:] = False
        self.counter += 1
        return inputs, kc, ks

    def run(self, inputs: tuple, key_client: np.ndarray, key_server: np.ndarray) -> TickOutput:
        """The jitted tick over the whole batch (blocking: run it off the event loop)."""
        e = self.engine
        state, keys, partner_id, ai_seat, fresh, active, counter = inputs
        t0 = time.perf_counter()
        nxt, joint, sparse, shaped, self.carries = e.fn(state, keys, partner_id, ai_seat, self.params,
                                                        e.partner_params, self.carries, fresh, active, counter,
                                                        e.base_key)
        self.state = jax.tree.map(np.array, nxt)
        return TickOutput(np.asarray(joint), np.asarray(sparse), np.asarray(shaped), key_client, key_server,
                          time.perf_counter() - t0)
