"""Featurized observation vectors (the BC input), jitted: 96-d (overcooked_ai 1.x) and 62-d (2019).

Both follow the reference exactly by default, quirks included (checked against golden vectors from the
reference engines, see ``tests/golden/FEATURIZE_SPEC.md``). The facts that matter:

* "closest X" = the tile of kind X that the player can interact with in the fewest actions (moves, turns
  by bumping, the final INTERACT), over (position, orientation) shortest paths precomputed from the static
  layout (:attr:`Layout.interact_cost`); the other player is ignored. Ties go to the first tile in the
  reference's list order: row-major for terrain tiles. Features are the delta ``tile - player`` as
  ``(dx, dy)``, or ``(0, 0)`` when nothing is reachable (or the object is held).
* **Reference quirk kept by default (both versions):** the standard reference planner
  (``NO_COUNTERS_PARAMS``) never lets a counter be a goal, so objects on counters (onions, dishes, soups)
  and empty counters are never "closest": those entries only ever see dispensers, or are always (0, 0).
  ``fixed=True`` lets counters count (dispensers first on ties, then counters row-major).
* **2019 quirks kept by default:** the one- and two-onion pot entries are always (0, 0) (the 2019 code reads
  keys its pot summary never writes); player 1's absolute position (entries 60-61) is player 0's. With
  ``fixed=True`` those entries hold the closest idle 1- and 2-item pots and player 1's own position.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxcook.env.layouts import DIRECTIONS, UNREACHABLE, Tile
from jaxcook.env.types import EnvParams, Obj, State

_DIRS = DIRECTIONS  # numpy: importing jaxcook must not start the XLA backend
_BIG = 4 * UNREACHABLE

FEATURES96_PER_PLAYER = (
    "orientation_N orientation_S orientation_E orientation_W "
    "held_onion held_soup held_dish held_tomato "
    "closest_onion_dx closest_onion_dy closest_tomato_dx closest_tomato_dy closest_dish_dx closest_dish_dy "
    "closest_soup_dx closest_soup_dy closest_soup_n_onions closest_soup_n_tomatoes "
    "closest_serving_dx closest_serving_dy closest_empty_counter_dx closest_empty_counter_dy "
    + " ".join(
        f"pot{k}_{n}"
        for k in (0, 1)
        for n in "exists is_empty is_full is_cooking is_ready num_onions num_tomatoes cook_time dx dy".split()
    )
    + " wall_N wall_S wall_E wall_W"
).split()
FEATURES62_PER_PLAYER = (
    "orientation_N orientation_S orientation_E orientation_W held_onion held_soup held_dish "
    "closest_onion_dx closest_onion_dy closest_empty_pot_dx closest_empty_pot_dy "
    "closest_one_onion_pot_dx closest_one_onion_pot_dy closest_two_onion_pot_dx closest_two_onion_pot_dy "
    "closest_cooking_pot_dx closest_cooking_pot_dy closest_ready_pot_dx closest_ready_pot_dy "
    "closest_dish_dx closest_dish_dy closest_soup_dx closest_soup_dy closest_serving_dx closest_serving_dy "
    "wall_N wall_S wall_E wall_W"
).split()


class _Finder:
    """Closest-tile searches for one player (its interact-cost row over the grid)."""

    def __init__(self, state: State, i: int, params: EnvParams, counters: bool):
        lay = params.layout
        self.terrain = lay.terrain
        h, w = self.terrain.shape
        x, y, d = state.pos[i, 0], state.pos[i, 1], state.dir[i]
        self.pos = state.pos[i]
        self.cost = lay.interact_cost[y, x, d].astype(jnp.int32)  # [H, W]
        self.counters = counters
        self.is_counter = self.terrain == Tile.COUNTER
        self.w = w

    def closest(self, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(found, (x, y)) of the first minimum-cost tile under ``mask`` (dispensers before counters)."""
        if not self.counters:
            mask = mask & ~self.is_counter
        reachable = mask & (self.cost < UNREACHABLE)
        key = jnp.where(reachable, self.cost * 2 + self.is_counter, _BIG).reshape(-1)
        # the first minimum as one integer min over (key, cell index) packed together, and the cell's (x, y) by
        # lax.rem/div of non-negative ints: the same answer as argmin and jnp's % and //, in a few ops instead of
        # their general (variadic reduce, sign-corrected) forms; featurize runs every env step, and its program
        # size is a large part of the trainer's compile
        hw = key.shape[0]
        if (_BIG + 1) * hw >= 2**31:  # static: a grid of ~50,000 cells would overflow the packing
            raise ValueError(f"featurized observations take grids of under {2**31 // (_BIG + 1)} cells, got {hw}")
        packed = jnp.min(key * hw + jnp.arange(hw, dtype=jnp.int32))
        k = jax.lax.rem(packed, jnp.int32(hw))
        found = packed < _BIG * hw
        xy = jnp.stack([jax.lax.rem(k, jnp.int32(self.w)), jax.lax.div(k, jnp.int32(self.w))])
        return found, xy

    def delta(self, mask: jax.Array, held_it: jax.Array | bool = False) -> jax.Array:
        found, xy = self.closest(mask)
        return jnp.where(found & ~held_it, xy - self.pos, 0)


def _walls(state: State, i: int, params: EnvParams) -> jax.Array:
    nb = state.pos[i][None, :] + _DIRS
    return (params.layout.terrain[nb[:, 1], nb[:, 0]] != Tile.FLOOR).astype(jnp.int32)


def _player_block96(state: State, i: int, params: EnvParams, counters: bool) -> jax.Array:
    terrain = params.layout.terrain
    f = _Finder(state, i, params, counters)
    held = state.held[i]
    loose = lambda code: (terrain == Tile.COUNTER) & (state.obj == code)
    is_pot = terrain == Tile.POT

    soup_found, soup_xy = f.closest(loose(Obj.SOUP))
    holds_soup = held == Obj.SOUP
    sx, sy = soup_xy[0], soup_xy[1]
    chosen_counts = jnp.where(soup_found, jnp.stack([state.soup_onions[sy, sx], state.soup_tomatoes[sy, sx]]), 0)
    soup_counts = jnp.where(holds_soup, state.held_soup[i], chosen_counts)
    soup_delta = jnp.where(soup_found & ~holds_soup, soup_xy - f.pos, 0)

    def pot_block(mask):
        found, xy = f.closest(mask)
        px, py = xy[0], xy[1]
        has = state.obj[py, px] == Obj.SOUP
        tick = state.soup_tick[py, px]
        on, to = state.soup_onions[py, px], state.soup_tomatoes[py, px]
        ready = has & (tick >= params.cook_time)
        cooking = has & (tick >= 0) & ~ready
        full = has & ((tick >= 0) | (on + to == 3))
        remaining = jnp.where(has & (tick >= 0), jnp.maximum(params.cook_time - tick, 0), 0)
        vals = jnp.stack(
            [
                jnp.int32(1),
                (~has).astype(jnp.int32),
                full.astype(jnp.int32),
                cooking.astype(jnp.int32),
                ready.astype(jnp.int32),
                jnp.where(has, on, 0),
                jnp.where(has, to, 0),
                remaining,
                xy[0] - f.pos[0],
                xy[1] - f.pos[1],
            ]
        )
        at = (jnp.arange(terrain.shape[0])[:, None] == py) & (jnp.arange(terrain.shape[1])[None, :] == px)
        return jnp.where(found, vals, 0), found & at

    pot0, taken0 = pot_block(is_pot)
    pot1, _ = pot_block(is_pot & ~taken0)
    parts = [
        jax.nn.one_hot(state.dir[i], 4, dtype=jnp.int32),
        jnp.stack([held == Obj.ONION, held == Obj.SOUP, held == Obj.DISH, held == Obj.TOMATO]).astype(jnp.int32),
        f.delta((terrain == Tile.ONION_DISPENSER) | loose(Obj.ONION), held == Obj.ONION),
        f.delta((terrain == Tile.TOMATO_DISPENSER) | loose(Obj.TOMATO), held == Obj.TOMATO),
        f.delta((terrain == Tile.DISH_DISPENSER) | loose(Obj.DISH), held == Obj.DISH),
        soup_delta,
        soup_counts,
        f.delta(terrain == Tile.SERVING),
        f.delta((terrain == Tile.COUNTER) & (state.obj == Obj.NONE)),
        pot0,
        pot1,
        _walls(state, i, params),
    ]
    return jnp.concatenate([p.astype(jnp.int32) for p in parts])


def _player_block62(state: State, i: int, params: EnvParams, fixed: bool) -> jax.Array:
    terrain = params.layout.terrain
    f = _Finder(state, i, params, counters=fixed)
    held = state.held[i]
    loose = lambda code: (terrain == Tile.COUNTER) & (state.obj == code)
    is_pot = terrain == Tile.POT
    has = is_pot & (state.obj == Obj.SOUP)
    items = state.soup_onions + state.soup_tomatoes
    tick = state.soup_tick
    ready = has & (items == 3) & (tick >= params.cook_time)
    cooking = has & (items == 3) & ~ready  # the 2019 engine: 3 items and not done, idle included
    if fixed:
        one = f.delta(has & (items == 1) & (tick < 0))
        two = f.delta(has & (items == 2) & (tick < 0))
    else:  # 2019 bug: these entries are always zero
        one = two = jnp.zeros((2,), jnp.int32)
    parts = [
        jax.nn.one_hot(state.dir[i], 4, dtype=jnp.int32),
        jnp.stack([held == Obj.ONION, held == Obj.SOUP, held == Obj.DISH]).astype(jnp.int32),
        f.delta((terrain == Tile.ONION_DISPENSER) | loose(Obj.ONION), held == Obj.ONION),
        f.delta(is_pot & ~has),
        one,
        two,
        f.delta(cooking),
        f.delta(ready),
        f.delta((terrain == Tile.DISH_DISPENSER) | loose(Obj.DISH), held == Obj.DISH),
        f.delta(loose(Obj.SOUP), held == Obj.SOUP),
        f.delta(terrain == Tile.SERVING),
        _walls(state, i, params),
    ]
    return jnp.concatenate([p.astype(jnp.int32) for p in parts])


def _both_players(block, state: State, params: EnvParams, fixed: bool) -> jax.Array:
    """``[2, F]``: one player's feature block for each player, as one vmapped computation over the player
    index (the same integers as two calls; the program holds the block once, which halves its compile)."""
    return jax.vmap(lambda i: block(state, i, params, fixed))(jnp.arange(2))


def featurized96(state: State, params: EnvParams, dtype=jnp.float32, fixed: bool = False) -> jax.Array:
    """overcooked_ai 1.x ``featurize_state`` (num_pots=2) for both players: ``[2, 96]``.

    ``v_i = [F(i) (46), F(other) (46), other.pos - i.pos (2), i.pos (2)]``; ``F`` is listed in
    ``FEATURES96_PER_PLAYER``. ``fixed=True`` lets objects on counters and empty counters be "closest".
    """
    blocks = _both_players(_player_block96, state, params, fixed)
    p = state.pos
    v0 = jnp.concatenate([blocks[0], blocks[1], p[1] - p[0], p[0]])
    v1 = jnp.concatenate([blocks[1], blocks[0], p[0] - p[1], p[1]])
    return jnp.stack([v0, v1]).astype(dtype)


def featurized62(state: State, params: EnvParams, dtype=jnp.float32, fixed: bool = False) -> jax.Array:
    """The 2019 ``featurize_state`` for both players: ``[2, 62]``, its bugs kept unless ``fixed``.

    ``v_0 = [G(0), G(1), p1 - p0, p0]``; ``v_1 = [G(1), G(0), p0 - p1, p0]`` (player 0's position: the 2019
    bug; ``fixed`` uses p1). ``G`` is listed in ``FEATURES62_PER_PLAYER``.
    """
    blocks = _both_players(_player_block62, state, params, fixed)
    p = state.pos
    v0 = jnp.concatenate([blocks[0], blocks[1], p[1] - p[0], p[0]])
    v1 = jnp.concatenate([blocks[1], blocks[0], p[0] - p[1], p[1] if fixed else p[0]])
    return jnp.stack([v0, v1]).astype(dtype)
