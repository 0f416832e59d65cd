"""Observations for both players, jitted: the lossless grid encodings (CNN input) and featurized vectors.

Lossless encodings follow the reference's ``lossless_state_encoding``: one ``(W, H, C)`` stack per player,
indexed ``[x, y, channel]``, the observing player's planes first. ``lossless26`` is the current release's
26-channel version (identical to the reference on every cell, checked by the differential tests);
``lossless20`` is the 2019 engine's 20-channel version (its channel list is documented on the function).
On a padded layout the cells outside the real grid are 0 in every channel.

Values are small non-negative integers; the default dtype is ``int8`` (4x less memory traffic than float32,
and on CPU faster to build than uint8; exact for cook times up to 127). Networks cast to float.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxcook.env.layouts import Tile
from jaxcook.env.types import EnvParams, Obj, State

LOSSLESS26_CHANNELS = (
    "player_self_loc",
    "player_other_loc",
    *(f"player_self_orientation_{d}" for d in range(4)),
    *(f"player_other_orientation_{d}" for d in range(4)),
    "pot_loc",
    "counter_loc",
    "onion_disp_loc",
    "tomato_disp_loc",
    "dish_disp_loc",
    "serve_loc",
    "onions_in_pot",
    "tomatoes_in_pot",
    "onions_in_soup",
    "tomatoes_in_soup",
    "soup_cook_time_remaining",
    "soup_done",
    "dishes",
    "onions",
    "tomatoes",
    "urgency",
)

LOSSLESS20_CHANNELS = (
    "player_self_loc",
    "player_other_loc",
    *(f"player_self_orientation_{d}" for d in range(4)),
    *(f"player_other_orientation_{d}" for d in range(4)),
    "pot_loc",
    "counter_loc",
    "onion_disp_loc",
    "dish_disp_loc",
    "serve_loc",
    "onions_in_pot",
    "onions_cook_time",
    "onion_soup_loc",
    "dishes",
    "onions",
)


_STATIC_TILES = (Tile.POT, Tile.COUNTER, Tile.ONION_DISPENSER, Tile.TOMATO_DISPENSER, Tile.DISH_DISPENSER, Tile.SERVING)
_STATIC_TILES_2019 = (Tile.POT, Tile.COUNTER, Tile.ONION_DISPENSER, Tile.DISH_DISPENSER, Tile.SERVING)


class _Planes:
    """Per-cell quantities both encodings use, computed x-major (``[W, H]``) so no final grid transpose."""

    def __init__(self, state: State, params: EnvParams):
        self.terrain = terrain = params.layout.terrain.T  # [W, H]
        w, h = terrain.shape
        xs = jnp.arange(w)[None, :, None]
        ys = jnp.arange(h)[None, None, :]
        self.loc = (xs == state.pos[:, 0, None, None]) & (ys == state.pos[:, 1, None, None])  # [2, W, H]
        self.orient = self.loc[:, None] & (state.dir[:, None, None, None] == jnp.arange(4)[None, :, None, None])
        self.obj = state.obj.T
        self.onions = state.soup_onions.T
        self.tomatoes = state.soup_tomatoes.T
        self.tick = state.soup_tick.T
        self.is_pot = terrain == Tile.POT
        self.soup = self.obj == Obj.SOUP
        self.state = state

    def held(self, code: int) -> jax.Array:
        """bool [W, H]: a player stands here holding ``code``."""
        return jnp.any(self.loc & (self.state.held == code)[:, None, None], axis=0)

    def held_soup(self, k: int) -> jax.Array:
        """int [W, H]: ingredient ``k`` (0 onions, 1 tomatoes) of held soups, at the holders' cells."""
        s = self.state
        amount = jnp.where(s.held == Obj.SOUP, s.held_soup[:, k], 0)
        return jnp.sum(self.loc * amount[:, None, None], axis=0)

    def static(self, tiles) -> list[jax.Array]:
        return [self.terrain == t for t in tiles]


def _assemble(planes: _Planes, shared: list[jax.Array], dtype) -> jax.Array:
    """[loc_self, loc_other, orient_self x4, orient_other x4] + shared, per player -> [2, W, H, C].

    Built channel-first (each plane a contiguous block, cheap to concatenate) and transposed once at the
    end: several times faster on CPU than stacking planes along a trailing channel axis.
    """
    loc, orient = planes.loc, planes.orient
    shared = jnp.stack([p.astype(dtype) for p in shared])  # [S, W, H]
    own = jnp.concatenate([loc[:, None], loc[::-1, None], orient, orient[::-1]], axis=1).astype(dtype)
    out = jnp.concatenate([own, jnp.broadcast_to(shared, (2,) + shared.shape)], axis=1)  # [2, C, W, H]
    return jnp.transpose(out, (0, 2, 3, 1))


def lossless26(state: State, params: EnvParams, dtype=jnp.int8) -> jax.Array:
    """The current release's 26-channel lossless encoding for both players: ``[2, W, H, 26]``.

    Soups in a pot: idle -> ``onions_in_pot``/``tomatoes_in_pot``; cooking or ready -> ``*_in_soup``,
    ``soup_cook_time_remaining = cook_time - tick`` and ``soup_done`` when ready. Soups elsewhere (counter or
    held) count as done with 0 time remaining. Held objects appear at the holder's cell. ``urgency`` is all
    ones when fewer than 40 steps remain in the horizon.
    """
    q = _Planes(state, params)
    idle = q.tick < 0
    pot_idle = q.soup & q.is_pot & idle
    pot_active = q.soup & q.is_pot & ~idle
    loose = q.soup & ~q.is_pot  # soups on counters
    in_soup = pot_active | loose
    shared = q.static(_STATIC_TILES) + [
        jnp.where(pot_idle, q.onions, 0),
        jnp.where(pot_idle, q.tomatoes, 0),
        jnp.where(in_soup, q.onions, 0) + q.held_soup(0),
        jnp.where(in_soup, q.tomatoes, 0) + q.held_soup(1),
        jnp.where(pot_active, params.cook_time - q.tick, 0),
        (pot_active & (q.tick >= params.cook_time)) | loose | q.held(Obj.SOUP),
        (q.obj == Obj.DISH) | q.held(Obj.DISH),
        (q.obj == Obj.ONION) | q.held(Obj.ONION),
        (q.obj == Obj.TOMATO) | q.held(Obj.TOMATO),
        jnp.broadcast_to(params.horizon - state.time < 40, q.terrain.shape),
    ]
    return _assemble(q, shared, dtype)


def lossless20(state: State, params: EnvParams, dtype=jnp.int8) -> jax.Array:
    """The 2019 engine's 20-channel lossless encoding for both players: ``[2, W, H, 20]``.

    Channels (``LOSSLESS20_CHANNELS``): the 10 player planes, then pot / counter / onion dispenser / dish
    dispenser / serving locations, then ``onions_in_pot`` (items of a soup in a pot, idle or cooking),
    ``onions_cook_time`` (ticks cooked so far, 0 while idle), ``onion_soup_loc`` (1 where a soup is outside a
    pot: on a counter or held), ``dishes`` and ``onions`` (loose or held). The 2019 engine had one ingredient:
    tomatoes (current-release grids only) are not encoded here.
    """
    q = _Planes(state, params)
    in_pot = q.soup & q.is_pot
    shared = q.static(_STATIC_TILES_2019) + [
        jnp.where(in_pot, q.onions, 0),
        jnp.where(in_pot, jnp.maximum(q.tick, 0), 0),
        (q.soup & ~q.is_pot) | q.held(Obj.SOUP),
        (q.obj == Obj.DISH) | q.held(Obj.DISH),
        (q.obj == Obj.ONION) | q.held(Obj.ONION),
    ]
    return _assemble(q, shared, dtype)
