"""The batch-minor engine: the same dynamics and observations over a batch of N envs stored batch *last*.

``jax.vmap(env.step)`` stores a batch with the env axis first: a grid is ``[N, H, W]``, an observation
``[N, 2, W, H, 26]``. XLA's CPU backend vectorises along the minor-most axis, so every elementwise op on such
a batch runs over rows of 5 or 26 bytes, and a 26-wide minor axis is several times slower to write than the
same bytes with the env axis minor (``benchmarks/env_steps.py`` has the numbers). This module runs the very
same rules with every leaf holding the env axis **last**: ``obj`` is ``[H, W, N]``, ``pos`` ``[2, 2, N]``,
the observation ``[2, W, H, 26, N]``, so each op is one vectorised loop over the envs.

The contract (``tests/test_batched.py``: all 91,102 human-data transitions and their observations, random
rollouts with auto-reset on the five layouts and a small one with tomatoes under both rule sets): every output
leaf equals ``jnp.moveaxis(vmapped_leaf, 0, -1)`` of the per-env engine (:mod:`jaxcook.env.dynamics`,
:mod:`jaxcook.env.observations`), bit for bit. Use :func:`to_batch_minor` / :func:`to_batch_major` to move
states between the two. One layout per batch (it may be padded); mixed-layout batches (stacked params) stay
with the vmapped engine. ``step`` takes one key for the whole batch (used only with ``random_start``, split
into one key per env, so it draws what ``vmap(Overcooked.step)`` draws with ``jax.random.split(key, N)``).

    env = BatchedOvercooked(obs="lossless26")
    obs, state = env.reset(keys, params)            # keys [N, 2]; obs [2, W, H, 26, N]
    obs, state, reward, done, info = env.step(key, state, actions, params)   # actions [2, N]
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.env.dynamics import interaction, reset_state
from jaxcook.env.env import AutoResetInfo, check_actions
from jaxcook.env.layouts import Tile
from jaxcook.env.observations import LOSSLESS26_CHANNELS
from jaxcook.env.types import GRID_DTYPE, NUM_ACTIONS, Action, EnvParams, Obj, Rules, State, StepInfo

_I8 = GRID_DTYPE


def to_batch_minor(tree):
    """Move the leading env axis of every leaf of a vmapped pytree (state, info, obs) to the end."""
    return jax.tree.map(lambda x: jnp.moveaxis(x, 0, -1), tree)


def to_batch_major(tree):
    """The inverse of :func:`to_batch_minor`: the trailing env axis back to the front."""
    return jax.tree.map(lambda x: jnp.moveaxis(x, -1, 0), tree)


def _check_params(params: EnvParams) -> None:
    if params.layout.terrain.ndim != 2:
        raise ValueError(
            "the batch-minor engine takes one layout for the whole batch (params of one layout); "
            f"got stacked params with terrain shape {params.layout.terrain.shape}: use jax.vmap(Overcooked.step)"
        )


def _materialize(tree):
    """The same values, computed once into buffers before anything reads them.

    XLA fuses cheap producers into every consumer: without this the observation's channel groups each
    recompute the whole step (every grid write, the cooking, the reset) per element they write, which made
    step + observation 1.9x slower than the two apart. ``optimization_barrier`` does not stop fusion on CPU; a
    conditional does. Its two branches compute the same values (identity, and ``x + 0`` so that XLA does not
    merge them), so the predicate does not matter; it only has to be a traced value XLA cannot fold.
    """
    leaves = jax.tree.leaves(tree)
    pred = leaves[0].reshape(-1)[0] >= 0
    return jax.lax.cond(pred, lambda t: t, lambda t: jax.tree.map(lambda x: x + jnp.zeros((), x.dtype), t), tree)


def _step_delta(direction: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(dx, dy) of an orientation / move action 0..3 = N, S, E, W (0 for STAY and INTERACT)."""
    dx = (direction == Action.EAST).astype(jnp.int32) - (direction == Action.WEST).astype(jnp.int32)
    dy = (direction == Action.SOUTH).astype(jnp.int32) - (direction == Action.NORTH).astype(jnp.int32)
    return dx, dy


class _Grids:
    """The four per-cell grids of a batch, flattened to ``[H * W, N]`` (a free reshape), and the cell writes of
    the step so far. A write is one cell per env; reads see the writes before them, but the grids themselves
    are written once, at the end (:meth:`written`): materialising the grids between the two players'
    interactions cost four extra passes over every cell."""

    NAMES = ("obj", "on", "to", "tk")

    def __init__(self, state: State):
        h, w, n = state.obj.shape
        self.shape = (h, w, n)
        self.grids = {name: a.reshape(h * w, n) for name, a in
                      zip(self.NAMES, (state.obj, state.soup_onions, state.soup_tomatoes, state.soup_tick))}
        self.writes: list[tuple[jax.Array, dict]] = []  # (cell [N], {name: value [N]}) in order

    def read(self, name: str, cell: jax.Array) -> jax.Array:
        """``grid[cell[n], n]`` for every env n, as the writes so far left it."""
        value = jnp.take_along_axis(self.grids[name], cell[None, :], axis=0, mode="clip")[0]
        for wcell, values in self.writes:
            value = jnp.where(cell == wcell, values[name], value)
        return value

    def any_cell(self, pred, mask: jax.Array) -> jax.Array:
        """Whether ``pred(obj)`` holds on any cell of ``mask`` ([C] bool), as the writes so far left the grid."""
        c = self.grids["obj"].shape[0]
        cells = jnp.arange(c, dtype=jnp.int32)[:, None]
        untouched = mask[:, None]
        for wcell, _ in self.writes:
            untouched = untouched & (cells != wcell[None, :])
        out = _any_rows(pred(self.grids["obj"]) & untouched)
        for k, (wcell, values) in enumerate(self.writes):
            last = jnp.ones_like(wcell, dtype=bool)
            for later, _ in self.writes[k + 1:]:
                last = last & (later != wcell)
            out = out | (pred(values["obj"]) & jnp.take(mask, wcell, mode="clip") & last)
        return out

    def write(self, cell: jax.Array, **values: jax.Array) -> None:
        self.writes.append((cell, values))

    def written(self) -> dict:
        """The grids with every write applied, ``[C, N]`` each."""
        cells = jnp.arange(self.grids["obj"].shape[0], dtype=jnp.int32)[:, None]
        out = {}
        for name, grid in self.grids.items():
            for wcell, values in self.writes:
                grid = jnp.where(cells == wcell[None, :], values[name][None, :], grid)
            out[name] = grid
        return out


def _sum_rows(x: jax.Array) -> jax.Array:
    """``x.sum(0)`` as int32 by unrolled row adds: XLA:CPU's reduce over a major axis of ``[C, N]`` does not
    vectorise over N and cost 100+ us per call at N = 4096 (this is a few us)."""
    rows = [x[k].astype(jnp.int32) for k in range(x.shape[0])]
    total = rows[0]
    for r in rows[1:]:
        total = total + r
    return total


def _any_rows(x: jax.Array) -> jax.Array:
    out = x[0]
    for k in range(1, x.shape[0]):
        out = out | x[k]
    return out


def _pot_summary(g: _Grids, params: EnvParams):
    """``dynamics._pot_summary`` over the pot cells only (rows gathered by the layout's pot list)."""
    lay = params.layout
    w = lay.terrain.shape[1]
    pot_cell = lay.pot_xy[:, 1] * w + lay.pot_xy[:, 0]  # [M]
    real = lay.pot_mask[:, None]
    obj, on, to, tk = (jnp.take(g.grids[k], pot_cell, axis=0) for k in _Grids.NAMES)  # [M, N]
    has_soup = real & (obj == Obj.SOUP)
    items = on + to
    started = has_soup & (tk >= 0)
    idle = has_soup & (tk < 0)
    n_full = _sum_rows(started | (idle & (items >= 3)))
    n_dish_need = _sum_rows(started | (idle & (items >= 1) & (items < 3)))
    return n_full, n_dish_need, jnp.sum(lay.pot_mask, dtype=jnp.int32)


def _interact(i: int, pos, dirs, held, held_soup, g: _Grids, action, params: EnvParams, terrain_flat, pots0):
    """Player ``i``'s INTERACT on the batch as it stands: the rules of ``dynamics.interaction`` on ``[N]``
    arrays; the faced cell's new contents are recorded as a write on ``g``."""
    w = params.layout.terrain.shape[1]
    dx, dy = _step_delta(dirs[i])
    cell = (pos[i, 1] + dy) * w + (pos[i, 0] + dx)  # [N]
    o, s_on, s_to, s_tk = (g.read(name, cell) for name in _Grids.NAMES)
    out = interaction(
        action, jnp.take(terrain_flat, cell, mode="clip"), o, s_on, s_to, s_tk, held[i], held_soup[i, 0],
        held_soup[i, 1], held[1 - i],
        dishes_on_counters=g.any_cell(lambda obj: obj == Obj.DISH, terrain_flat == Tile.COUNTER),
        held_dishes=_sum_rows(held == Obj.DISH), pots0=pots0, params=params,
    )
    # the per-env values to write, materialised: fused into the [C, N] masked writes they were recomputed per cell
    cell, cell_obj, cell_on, cell_to, cell_tk = _materialize(
        (cell, out.cell_obj, out.cell_onions, out.cell_tomatoes, out.cell_tick))
    g.write(cell, obj=cell_obj, on=cell_on, to=cell_to, tk=cell_tk)
    held = held.at[i].set(out.held)
    held_soup = held_soup.at[i].set(jnp.stack([out.held_soup_onions, out.held_soup_tomatoes]))
    return held, held_soup, out.sparse, out.shaped, out.events


def transition(state: State, actions: jax.Array, params: EnvParams) -> tuple[State, StepInfo]:
    """One joint step of every env, without reset. ``state`` batch-last; ``actions`` int [2, N]."""
    _check_params(params)
    terrain_flat = params.layout.terrain.reshape(-1)
    w = params.layout.terrain.shape[1]
    actions = actions.astype(jnp.int32)
    actions = jnp.where((actions >= 0) & (actions < NUM_ACTIONS), actions, jnp.int32(Action.STAY))
    g = _Grids(state)
    pots0 = _pot_summary(g, params)
    held, held_soup = state.held, state.held_soup
    held, held_soup, sp0, sh0, ev0 = _interact(0, state.pos, state.dir, held, held_soup, g, actions[0], params,
                                               terrain_flat, pots0)
    held, held_soup, sp1, sh1, ev1 = _interact(1, state.pos, state.dir, held, held_soup, g, actions[1], params,
                                               terrain_flat, pots0)

    # movement (dynamics._move)
    moving = actions < Action.STAY
    dx, dy = _step_delta(actions)
    cand = state.pos + jnp.stack([dx, dy], axis=1)  # [2 players, 2, N]
    cand_floor = jnp.take(terrain_flat, cand[:, 1] * w + cand[:, 0], mode="clip") == Tile.FLOOR
    new_pos = jnp.where((moving & cand_floor)[:, None], cand, state.pos)
    new_dir = jnp.where(moving, actions, state.dir)
    same_cell = (new_pos[0, 0] == new_pos[1, 0]) & (new_pos[0, 1] == new_pos[1, 1])
    swap = ((new_pos[0, 0] == state.pos[1, 0]) & (new_pos[0, 1] == state.pos[1, 1])
            & (new_pos[1, 0] == state.pos[0, 0]) & (new_pos[1, 1] == state.pos[0, 1]))
    collided = same_cell | swap
    new_pos = jnp.where(collided, state.pos, new_pos)

    # environment effects (dynamics._cook), on the grids as the interactions left them: the two cell writes are
    # applied here, in the same fused loop as the cooking (the written values are materialised per env)
    grids = g.written()
    is_soup = grids["obj"] == Obj.SOUP
    tick = grids["tk"]
    auto = (params.rules == Rules.R2019) & is_soup & (tick < 0) & (grids["on"] + grids["to"] == 3)
    tick = jnp.where(auto, jnp.zeros_like(tick), tick)
    cooking = is_soup & (tick >= 0) & (tick < params.cook_time)
    grids["tk"] = jnp.where(cooking, tick + jnp.ones_like(tick), tick)
    h, w_, n = g.shape
    shaped_grids = {field: grids[name].reshape(h, w_, n) for field, name in
                    (("obj", "obj"), ("soup_onions", "on"), ("soup_tomatoes", "to"), ("soup_tick", "tk"))}

    events = jnp.stack([ev0, ev1])  # [2, E, N]
    sparse = jnp.stack([sp0, sp1]).astype(jnp.float32)
    state = state.replace(
        pos=new_pos, dir=new_dir.astype(jnp.int32), held=held, held_soup=held_soup, **shaped_grids,
        time=state.time + 1,
        event_counts=state.event_counts + events.astype(jnp.int32),
        sparse_return=state.sparse_return + (sparse[0] + sparse[1]),
    )
    info = StepInfo(sparse_by_player=sparse, shaped_by_player=jnp.stack([sh0, sh1]).astype(jnp.float32),
                    events=events, collided=collided)
    return state, info


# ---- observations, batch-last

_C26 = {name: k for k, name in enumerate(LOSSLESS26_CHANNELS)}
_TERRAIN_CHANNELS = {"pot_loc": Tile.POT, "counter_loc": Tile.COUNTER, "onion_disp_loc": Tile.ONION_DISPENSER,
                     "tomato_disp_loc": Tile.TOMATO_DISPENSER, "dish_disp_loc": Tile.DISH_DISPENSER,
                     "serve_loc": Tile.SERVING}


def lossless26(state: State, params: EnvParams, dtype=jnp.int8) -> jax.Array:
    """``observations.lossless26`` of every env: ``[2, W, H, 26, N]`` (equal to the vmapped one, env axis last).

    Built as ``[view, cell, channel, N]`` (cells x-major, a free reshape to ``[2, W, H, 26, N]``) from a few
    channel groups, each one int8 expression broadcast from ``[cell, N]`` planes and ``[view, N]`` codes, joined
    by one concatenate. On XLA:CPU the form matters more than the work: stacks inside the fused loop, 5-D
    broadcasts or int32 arithmetic made the same observation 3-6x slower.
    """
    _check_params(params)
    i8 = jnp.int8
    terrain = params.layout.terrain.T.reshape(-1)  # [C] cells x-major, as the observation indexes [x, y]
    h, w, n = state.obj.shape
    cells = lambda a: jnp.transpose(a, (1, 0, 2)).reshape(w * h, n)
    obj, s_on, s_to, tick = (cells(a) for a in (state.obj, state.soup_onions, state.soup_tomatoes, state.soup_tick))
    player_cell = (state.pos[:, 0] * h + state.pos[:, 1]).astype(i8)  # [2, N]
    cc = jnp.arange(w * h, dtype=i8)[:, None]  # [C, 1]
    at = [cc == player_cell[p] for p in range(2)]  # [C, N]
    is_pot = (terrain == Tile.POT)[:, None]
    is_counter = (terrain == Tile.COUNTER)[:, None]
    is_floor = (terrain == Tile.FLOOR)[:, None]
    zero = jnp.zeros((), i8)

    # objects outside pots: on a counter, or held (at the holder's cell; players never share a cell)
    held, held_soup = state.held.astype(i8), state.held_soup.astype(i8)
    here = [at[p] & is_floor for p in range(2)]
    held_obj = jnp.where(here[0], held[0], jnp.where(here[1], held[1], zero))
    held_on = jnp.where(here[0], held_soup[0, 0], jnp.where(here[1], held_soup[1, 0], zero))
    held_to = jnp.where(here[0], held_soup[0, 1], jnp.where(here[1], held_soup[1, 1], zero))
    loose = jnp.where(is_floor, held_obj, jnp.where(is_counter, obj, zero))
    soup_out = loose == Obj.SOUP
    pot_soup = is_pot & (obj == Obj.SOUP)
    idle = tick < 0
    cooking_or_ready = pot_soup & ~idle
    cook_time = params.cook_time.astype(i8)
    # pot and soup contents (channels 16..21, the same in both views) from six planes: the soup's items at
    # each cell (in a pot, on a counter or in a holder's hands), where they count as "in pot" (an idle pot)
    # or "in soup" (a cooking or ready pot, or a finished soup outside), the cook time left and "done"
    items_on = jnp.where(is_floor, held_on, s_on)
    items_to = jnp.where(is_floor, held_to, s_to)
    in_pot = pot_soup & idle
    in_soup = cooking_or_ready | soup_out
    remaining = jnp.where(cooking_or_ready, cook_time - tick, zero)
    done = (cooking_or_ready & (tick >= cook_time)) | soup_out
    # players (channels 0..9), the observer first: a player lights its loc channel and one orientation
    code = jnp.stack([player_cell, player_cell[::-1]])  # [view, self/other, N]
    dirs = state.dir.astype(i8)
    dirs = jnp.stack([dirs, dirs[::-1]])
    c4d = jnp.arange(w * h, dtype=i8)[None, :, None, None]  # [1, C, 1, 1]
    ch = jnp.arange(10, dtype=i8)[None, None, :, None]
    row = lambda a: a[:, None, None, :]
    players = (((c4d == row(code[:, 0])) & ((ch == 0) | (ch == 2 + row(dirs[:, 0]))))
               | ((c4d == row(code[:, 1])) & ((ch == 1) | (ch == 6 + row(dirs[:, 1])))))
    # terrain (10..15): constants of the layout
    tiles = jnp.stack([terrain == tile for tile in _TERRAIN_CHANNELS.values()], axis=-1)  # [C, 6]
    tiles = jnp.broadcast_to(tiles[None, :, :, None], (2, w * h, 6, n))
    # loose dishes / onions / tomatoes (22..24) and urgency (25)
    loose_ch = jnp.where(loose == Obj.DISH, i8(0), jnp.where(loose == Obj.ONION, i8(1),
                         jnp.where(loose == Obj.TOMATO, i8(2), i8(-1))))
    urgent = (terrain != Tile.PAD)[:, None] & (params.horizon - state.time < 40)  # [C, N]
    # materialised once (a few [C, N] planes), not recomputed for every view and channel of the output
    items_on, items_to, in_pot, in_soup, remaining, done, loose_ch, urgent = _materialize(
        (items_on, items_to, in_pot, in_soup, remaining, done, loose_ch, urgent))
    c4 = jnp.arange(4, dtype=i8)[:, None]
    rest = (c4 == loose_ch[:, None]) | ((c4 == 3) & urgent[:, None])  # [C, 4, N]
    c6 = jnp.arange(6, dtype=i8)[:, None]
    counted = jnp.where(c6 < 2, in_pot[:, None], in_soup[:, None])
    items = jnp.where(c6 % 2 == 0, items_on[:, None], items_to[:, None])
    contents = jnp.where(c6 < 4, jnp.where(counted, items, zero),
                         jnp.where(c6 == 4, remaining[:, None], done[:, None].astype(i8)))  # [C, 6, N]
    groups = [players, tiles, jnp.broadcast_to(contents[None], (2, w * h, 6, n)),
              jnp.broadcast_to(rest[None], (2, w * h, 4, n))]
    out = jnp.concatenate([g.astype(dtype) for g in groups], axis=2)
    return out.reshape(2, w, h, len(LOSSLESS26_CHANNELS), n)


OBSERVATIONS = {"lossless26": lossless26}


@dataclasses.dataclass(frozen=True)
class BatchedOvercooked:
    """``Overcooked`` for a whole batch at once, env axis last (see the module docstring)."""

    obs: str = "lossless26"
    obs_dtype: type = jnp.int8
    random_start: bool = False

    num_agents: ClassVar[int] = 2
    num_actions: ClassVar[int] = NUM_ACTIONS

    def __post_init__(self):
        if self.obs not in OBSERVATIONS:
            raise ValueError(f"unknown observation {self.obs!r} for the batch-minor engine; "
                             f"choose from {sorted(OBSERVATIONS)}")

    def observe(self, state: State, params: EnvParams) -> jax.Array:
        return OBSERVATIONS[self.obs](state, params, dtype=self.obs_dtype)

    def reset(self, keys: jax.Array, params: EnvParams) -> tuple[jax.Array, State]:
        """One start state per key (``keys``: [N, 2]); batch-last."""
        state = to_batch_minor(jax.vmap(reset_state, in_axes=(0, None, None))(keys, params, self.random_start))
        return self.observe(state, params), state

    def step_env(self, state: State, actions: jax.Array, params: EnvParams):
        """The bare transition of every env: (state, info). ``actions``: int [2, N] (player, env)."""
        n = state.time.shape[-1]
        if np.shape(actions) != (2, n):
            raise ValueError(f"the batch-minor step takes actions of shape (2, N) = (2, {n}) (player, env); "
                             f"got {np.shape(actions)}")
        check_actions(jnp.swapaxes(jnp.asarray(actions), 0, 1))  # dtype and (when concrete) range, as per env
        return transition(state, jnp.asarray(actions), params)

    def step(self, key: jax.Array, state: State, actions: jax.Array, params: EnvParams):
        """Every env one step, finished games reset: (obs, state, reward [N], done [N], info)."""
        state, reward, done, info = self.step_state(key, state, actions, params)
        return self.observe(state, params), state, reward, done, info

    def step_state(self, key: jax.Array, state: State, actions: jax.Array, params: EnvParams):
        """:meth:`step` without the observation: (state, reward, done, info)."""
        next_state, info = self.step_env(state, actions, params)
        done = next_state.time >= params.horizon
        n = done.shape[0]
        if self.random_start:
            fresh = to_batch_minor(jax.vmap(reset_state, in_axes=(0, None, None))(
                jax.random.split(key, n), params, True))
        else:
            fresh = jax.tree.map(lambda x: x[..., None], reset_state(key, params, False))
        out_state = _materialize(jax.tree.map(lambda r, x: jnp.where(done, r, x), fresh, next_state))
        reward = info.sparse_by_player[0] + info.sparse_by_player[1]
        info = AutoResetInfo(**{f.name: getattr(info, f.name) for f in dataclasses.fields(StepInfo)},
                             final_state=next_state)
        return out_state, reward, done, info

    def final_observation(self, info: AutoResetInfo, params: EnvParams) -> jax.Array:
        """Observation of the pre-reset states of a step (compute it only where you need it)."""
        return self.observe(info.final_state, params)
