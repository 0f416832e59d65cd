"""Observations for both players, jitted: the lossless grid encodings (CNN input) and featurized vectors.

Lossless encodings follow the reference's ``lossless_state_encoding``: one ``(W, H, C)`` stack per player,
indexed ``[x, y, channel]``, the observing player's planes first. ``lossless26`` is the current release's
26-channel version (identical to the reference on every cell, checked by the differential tests);
``lossless20`` is the 2019 engine's 20-channel version (its channel list is documented on the function).
On a padded layout the cells outside the real grid are 0 in every channel.

Values are small non-negative integers; the default dtype is ``uint8`` (4x less memory traffic than float32,
exact for cook times below 256). Networks cast to float.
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


def _player_planes(state: State, shape: tuple[int, int]) -> tuple[jax.Array, jax.Array]:
    """bool [2, H, W] location planes and bool [2, 4, H, W] orientation planes, per player."""
    h, w = shape
    ys = jnp.arange(h)[None, :, None]
    xs = jnp.arange(w)[None, None, :]
    loc = (ys == state.pos[:, 1, None, None]) & (xs == state.pos[:, 0, None, None])  # [2, H, W]
    orient = loc[:, None] & (state.dir[:, None, None, None] == jnp.arange(4)[None, :, None, None])
    return loc, orient


def _held_grid(state: State, loc: jax.Array, code: int) -> jax.Array:
    """bool [H, W]: a player stands here holding ``code``."""
    return jnp.any(loc & (state.held == code)[:, None, None], axis=0)


def _held_soup_grid(state: State, loc: jax.Array, k: int) -> jax.Array:
    """int [H, W]: ingredient ``k`` (0 onions, 1 tomatoes) of held soups, at the holders' cells."""
    amount = jnp.where(state.held == Obj.SOUP, state.held_soup[:, k], 0)
    return jnp.sum(loc * amount[:, None, None], axis=0)


def _per_player(own: jax.Array, other_first: bool) -> jax.Array:
    return own[::-1] if other_first else own


def _assemble(player_ch, shared_ch, dtype) -> jax.Array:
    """Per player: [loc_self, loc_other, orient_self x4, orient_other x4] + shared; -> [2, W, H, C]."""
    loc, orient = player_ch
    views = []
    for i in (0, 1):
        j = 1 - i
        planes = [loc[i], loc[j], *orient[i], *orient[j], *shared_ch]
        views.append(jnp.stack([p.astype(dtype) for p in planes], axis=-1))  # [H, W, C]
    return jnp.transpose(jnp.stack(views), (0, 2, 1, 3))  # [2, W, H, C]


def lossless26(state: State, params: EnvParams, dtype=jnp.uint8) -> jax.Array:
    """The current release's 26-channel lossless encoding for both players: ``[2, W, H, 26]``.

    Soups in a pot: idle -> ``onions_in_pot``/``tomatoes_in_pot``; cooking or ready -> ``*_in_soup``,
    ``soup_cook_time_remaining = cook_time - tick`` and ``soup_done`` when ready. Soups elsewhere (counter or
    held) count as done with 0 time remaining. Held objects appear at the holder's cell. ``urgency`` is all
    ones when fewer than 40 steps remain in the horizon.
    """
    terrain = params.layout.terrain
    shape = terrain.shape
    loc, orient = _player_planes(state, shape)
    is_pot = terrain == Tile.POT
    soup = state.obj == Obj.SOUP
    in_pot = soup & is_pot
    idle = state.soup_tick < 0
    pot_idle = in_pot & idle
    pot_active = in_pot & ~idle
    loose_soup = soup & ~is_pot  # soups on counters
    held_soup_here = _held_grid(state, loc, Obj.SOUP)
    held_on = _held_soup_grid(state, loc, 0)
    held_to = _held_soup_grid(state, loc, 1)
    on, to = state.soup_onions, state.soup_tomatoes
    onions_in_soup = jnp.where(pot_active | loose_soup, on, 0) + held_on
    tomatoes_in_soup = jnp.where(pot_active | loose_soup, to, 0) + held_to
    remaining = jnp.where(pot_active, params.cook_time - state.soup_tick, 0)
    done = (pot_active & (state.soup_tick >= params.cook_time)) | loose_soup | held_soup_here
    urgency = jnp.broadcast_to(params.horizon - state.time < 40, shape)
    shared = [
        is_pot,
        terrain == Tile.COUNTER,
        terrain == Tile.ONION_DISPENSER,
        terrain == Tile.TOMATO_DISPENSER,
        terrain == Tile.DISH_DISPENSER,
        terrain == Tile.SERVING,
        jnp.where(pot_idle, on, 0),
        jnp.where(pot_idle, to, 0),
        onions_in_soup,
        tomatoes_in_soup,
        remaining,
        done,
        (state.obj == Obj.DISH) | _held_grid(state, loc, Obj.DISH),
        (state.obj == Obj.ONION) | _held_grid(state, loc, Obj.ONION),
        (state.obj == Obj.TOMATO) | _held_grid(state, loc, Obj.TOMATO),
        urgency,
    ]
    return _assemble((loc, orient), shared, dtype)


def lossless20(state: State, params: EnvParams, dtype=jnp.uint8) -> jax.Array:
    """The 2019 engine's 20-channel lossless encoding for both players: ``[2, W, H, 20]``.

    Channels (``LOSSLESS20_CHANNELS``): the 10 player planes, then pot / counter / onion dispenser / dish
    dispenser / serving locations, then ``onions_in_pot`` (items of a soup in a pot, idle or cooking),
    ``onions_cook_time`` (ticks cooked so far, 0 while idle), ``onion_soup_loc`` (1 where a soup is outside a
    pot: on a counter or held), ``dishes`` and ``onions`` (loose or held). The 2019 engine had one ingredient:
    tomatoes (current-release grids only) are not encoded here.
    """
    terrain = params.layout.terrain
    shape = terrain.shape
    loc, orient = _player_planes(state, shape)
    is_pot = terrain == Tile.POT
    soup = state.obj == Obj.SOUP
    in_pot = soup & is_pot
    shared = [
        is_pot,
        terrain == Tile.COUNTER,
        terrain == Tile.ONION_DISPENSER,
        terrain == Tile.DISH_DISPENSER,
        terrain == Tile.SERVING,
        jnp.where(in_pot, state.soup_onions, 0),
        jnp.where(in_pot, jnp.maximum(state.soup_tick, 0), 0),
        (soup & ~is_pot) | _held_grid(state, loc, Obj.SOUP),
        (state.obj == Obj.DISH) | _held_grid(state, loc, Obj.DISH),
        (state.obj == Obj.ONION) | _held_grid(state, loc, Obj.ONION),
    ]
    return _assemble((loc, orient), shared, dtype)
