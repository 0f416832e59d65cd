"""Typed pytrees of the simulator: the state, the traced parameters, per-step info, and the codes they use."""

from __future__ import annotations

from enum import IntEnum

import jax
import jax.numpy as jnp
from flax import struct

from jaxcook.env.layouts import Layout


class Action(IntEnum):
    """Action indices, as the reference engine orders them."""

    NORTH = 0
    SOUTH = 1
    EAST = 2
    WEST = 3
    STAY = 4
    INTERACT = 5


NUM_ACTIONS = 6

#: dtype of the per-cell grids of a State: int8 keeps a batch of states 4x smaller than int32, and the step
#: is memory-bound (int8 grids made the vmapped step 3.7x faster on CPU). Cook ticks must stay below 128.
GRID_DTYPE = jnp.int8
MAX_COOK_TIME = 127


class Obj(IntEnum):
    """Object codes, for held objects and objects resting on a cell (counters and pots)."""

    NONE = 0
    ONION = 1
    TOMATO = 2
    DISH = 3
    SOUP = 4


OBJ_NAMES = {Obj.ONION: "onion", Obj.TOMATO: "tomato", Obj.DISH: "dish", Obj.SOUP: "soup"}


class Rules(IntEnum):
    """Rule sets. ``R2019``: a pot starts cooking by itself when its 3rd item goes in (the 2019 paper, its
    human data and baselines; the default). ``INTERACT``: it starts only when an empty-handed player
    interacts with an idle pot holding >= 1 item (overcooked_ai >= 1.0)."""

    R2019 = 0
    INTERACT = 1


#: The reference engine's event log, in its order (overcooked_mdp.EVENT_TYPES).
EVENT_TYPES = (
    "tomato_pickup",
    "useful_tomato_pickup",
    "tomato_drop",
    "useful_tomato_drop",
    "potting_tomato",
    "onion_pickup",
    "useful_onion_pickup",
    "onion_drop",
    "useful_onion_drop",
    "potting_onion",
    "dish_pickup",
    "useful_dish_pickup",
    "dish_drop",
    "useful_dish_drop",
    "soup_pickup",
    "soup_delivery",
    "soup_drop",
    "optimal_onion_potting",
    "optimal_tomato_potting",
    "viable_onion_potting",
    "viable_tomato_potting",
    "catastrophic_onion_potting",
    "catastrophic_tomato_potting",
    "useless_onion_potting",
    "useless_tomato_potting",
)
Event = IntEnum("Event", {name.upper(): i for i, name in enumerate(EVENT_TYPES)})
NUM_EVENTS = len(EVENT_TYPES)


@struct.dataclass
class State:
    """One game's state. Grids are ``[H, W]`` indexed ``[y, x]``; positions are ``(x, y)``.

    Objects rest on counters and pots (a pot holding anything holds a ``SOUP``). A soup is
    ``(onions, tomatoes, tick)`` with ``tick = -1`` while idle (not cooking), ``0 .. cook_time - 1`` while
    cooking and ``>= cook_time`` when ready. Held soups are always ready (only a ready soup can be taken).
    """

    pos: jax.Array  # int32 [2, 2]  (player, (x, y))
    dir: jax.Array  # int32 [2]     orientation index 0..3 = N, S, E, W
    held: jax.Array  # int32 [2]    Obj code held by each player
    held_soup: jax.Array  # int32 [2, 2]  (onions, tomatoes) of a held soup; 0 otherwise
    obj: jax.Array  # int8 [H, W]  Obj code resting on each cell
    soup_onions: jax.Array  # int8 [H, W]
    soup_tomatoes: jax.Array  # int8 [H, W]
    soup_tick: jax.Array  # int8 [H, W]  -1 idle (or no soup)
    time: jax.Array  # int32 []  steps taken this episode
    event_counts: jax.Array  # int32 [2, NUM_EVENTS]  per-episode per-player event counters
    sparse_return: jax.Array  # float32 []  team sparse return so far this episode


@struct.dataclass
class EnvParams:
    """Traced parameters (a pytree: vmap over it to mix layouts or constants in one batch).

    Defaults are the reference's for the five classic layouts; build with :func:`jaxcook.env.make_params`.
    """

    layout: Layout
    rules: jax.Array = struct.field(default_factory=lambda: jnp.int32(Rules.R2019))  # Rules code
    cook_time: jax.Array = struct.field(default_factory=lambda: jnp.int32(20))
    soup_value: jax.Array = struct.field(default_factory=lambda: jnp.float32(20.0))  # 3-onion soup
    onion_in_pot_reward: jax.Array = struct.field(default_factory=lambda: jnp.float32(3.0))
    dish_pickup_reward: jax.Array = struct.field(default_factory=lambda: jnp.float32(3.0))
    soup_pickup_reward: jax.Array = struct.field(default_factory=lambda: jnp.float32(5.0))
    horizon: jax.Array = struct.field(default_factory=lambda: jnp.int32(400))


@struct.dataclass
class StepInfo:
    """What one step did, per player."""

    sparse_by_player: jax.Array  # float32 [2]  delivery reward credited to the player who delivered
    shaped_by_player: jax.Array  # float32 [2]  shaped reward (potting, useful dish pickup, soup pickup)
    events: jax.Array  # bool [2, NUM_EVENTS]
    collided: jax.Array  # bool []  both players' moves were cancelled by a collision
