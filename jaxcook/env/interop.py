"""Conversion between jaxcook states and the reference engine's state dicts.

Two dict formats exist and both are read and written:

* ``"2019"``: the NeurIPS 2019 engine and its human data (``state`` strings of the trial pickles):
  ``objects`` is a dict keyed ``"x,y"``, a soup is ``{"name": "soup", "position": [x, y],
  "state": [soup_type, n_items, cook_ticks]}`` with ``cook_ticks = 0`` for a soup not cooking.
* ``"current"``: overcooked_ai >= 1.0 (``OvercookedState.to_dict``): ``objects`` is a list, a soup has
  ``_ingredients`` and ``cooking_tick`` (-1 while idle), plus ``timestep``.

Reading is host-side numpy (fast enough for the 91,102 human-data rows); the result is a
:class:`~jaxcook.env.types.State`. A malformed dict raises :class:`StateDictError` naming the problem.
"""

from __future__ import annotations

import ast
import json
import re
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.env.layouts import DIRECTIONS, Layout, Tile
from jaxcook.env.types import GRID_DTYPE, NUM_EVENTS, EnvParams, Obj, State

_DIR_INDEX = {tuple(int(v) for v in d): i for i, d in enumerate(DIRECTIONS)}
_NAME_TO_OBJ = {"onion": int(Obj.ONION), "tomato": int(Obj.TOMATO), "dish": int(Obj.DISH), "soup": int(Obj.SOUP)}
# plain ints for the per-row checks (an IntEnum member lookup is a slow attribute access, a million times per parse)
_FLOOR, _COUNTER, _POT, _NONE = int(Tile.FLOOR), int(Tile.COUNTER), int(Tile.POT), int(Obj.NONE)


class StateDictError(ValueError):
    """A reference state dict that does not describe a valid state of the given layout."""


# A Python literal of dicts, lists, numbers, True/False/None and strings without quotes or escapes inside is JSON
# once its strings are double-quoted and its three names spelled the JSON way outside the strings. json reads it
# ~5x faster than ast.literal_eval, and to the same value; anything else (a tuple, an escape, a trailing comma, a
# set, another name, JSON's own true/NaN) fails json and goes to ast, which decides.
_JSONISH = re.compile(r"[\w\s\[\]{}:,.'+-]*")


def _not_python(name: str):
    raise ValueError(f"{name} is JSON, not a Python literal")


def python_literal(text: str) -> Any:
    """``ast.literal_eval(text)``, through json where the text is JSON in Python's spelling."""
    if _JSONISH.fullmatch(text):
        parts = text.split("'")  # with no quote inside a string: even parts are outside strings, odd parts inside
        if len(parts) % 2:
            for k in range(0, len(parts), 2):
                bare = parts[k]
                if "true" in bare or "false" in bare or "null" in bare:  # JSON's names are not Python's
                    break
                parts[k] = bare.replace("True", "true").replace("False", "false").replace("None", "null")
            else:
                try:
                    return json.loads('"'.join(parts), parse_constant=_not_python)
                except ValueError:
                    pass
    return ast.literal_eval(text)


def parse_state_string(text: str) -> dict:
    """Parse a human-data ``state`` string (a Python repr, single quotes) into a dict."""
    try:
        value = python_literal(text)
    except (ValueError, SyntaxError) as e:
        raise StateDictError(f"state string is not a Python literal: {e}") from None
    if not isinstance(value, dict):
        raise StateDictError(f"state string holds a {type(value).__name__}, not a dict")
    return value


def _xy(value: Any, what: str) -> tuple[int, int]:
    try:
        x, y = value
        return int(x), int(y)
    except (TypeError, ValueError):
        raise StateDictError(f"{what} must be a pair (x, y), got {value!r}") from None


def _soup_fields(obj: Mapping, what: str, cook_time: int) -> tuple[int, int, int]:
    """(onions, tomatoes, tick) of a soup dict in either format; tick -1 = idle."""
    if "state" in obj:  # 2019 legacy format
        try:
            soup_type, n, t = obj["state"]
            n, t = int(n), int(t)
        except (TypeError, ValueError):
            raise StateDictError(
                f"{what}: soup 'state' must be [type, n_items, cook_ticks], got {obj['state']!r}") from None
        if soup_type not in ("onion", "tomato"):
            raise StateDictError(f"{what}: unknown soup type {soup_type!r}")
        if not 0 <= n <= 3:
            raise StateDictError(f"{what}: a soup holds 0..3 items, got {n}")
        if t < 0:
            raise StateDictError(f"{what}: negative cook ticks {t}")
        # the reference: cooking_tick = -1 if time == 0 else time; finished (time >= 20) -> cook_time
        tick = -1 if t == 0 else (cook_time if t >= 20 else min(t, cook_time))
        return (n, 0, tick) if soup_type == "onion" else (0, n, tick)
    if "_ingredients" in obj:
        names = [ing.get("name") if isinstance(ing, Mapping) else ing for ing in obj["_ingredients"]]
        bad = [n for n in names if n not in ("onion", "tomato")]
        if bad:
            raise StateDictError(f"{what}: unknown soup ingredient(s) {bad}")
        if len(names) > 3:
            raise StateDictError(f"{what}: a soup holds at most 3 items, got {len(names)}")
        tick = int(obj.get("cooking_tick", obj.get("_cooking_tick", -1)))
        if not -1 <= tick <= cook_time:
            raise StateDictError(f"{what}: cooking_tick {tick} outside -1..cook_time ({cook_time})")
        return names.count("onion"), names.count("tomato"), tick
    raise StateDictError(f"{what}: soup has neither 'state' (2019) nor '_ingredients' (current)")


def state_arrays_from_dict(d: Mapping, terrain: np.ndarray, cook_time: int = 20) -> dict[str, np.ndarray]:
    """Numpy fields of a :class:`State` from a reference state dict (either format), validated."""
    if not isinstance(d, Mapping):
        raise StateDictError(f"a state dict is required, got {type(d).__name__}")
    for key in ("players", "objects"):
        if key not in d:
            raise StateDictError(f"state dict has no {key!r} key")
    h, w = terrain.shape
    terrain = terrain.tolist() if isinstance(terrain, np.ndarray) else terrain
    players = d["players"]
    if not isinstance(players, Sequence) or len(players) != 2:
        raise StateDictError(f"state dict must have exactly 2 players, got {players!r:.80}")
    pos = np.zeros((2, 2), np.int32)
    dirs = np.zeros((2,), np.int32)
    held = np.zeros((2,), np.int32)
    held_soup = np.zeros((2, 2), np.int32)
    for i, p in enumerate(players):
        if not isinstance(p, Mapping) or "position" not in p or "orientation" not in p:
            raise StateDictError(f"player {i} needs 'position' and 'orientation'")
        x, y = _xy(p["position"], f"player {i} position")
        if not (0 <= x < w and 0 <= y < h) or terrain[y][x] != _FLOOR:
            raise StateDictError(f"player {i} at {(x, y)} is not on a floor cell of the layout")
        o = _xy(p["orientation"], f"player {i} orientation")
        if o not in _DIR_INDEX:
            raise StateDictError(f"player {i} orientation {o} is not one of N/S/E/W")
        pos[i] = (x, y)
        dirs[i] = _DIR_INDEX[o]
        ho = p.get("held_object")
        if ho is not None:
            name = ho.get("name") if isinstance(ho, Mapping) else None
            if name not in _NAME_TO_OBJ:
                raise StateDictError(f"player {i} holds an unknown object {name!r}")
            held[i] = _NAME_TO_OBJ[name]
            if name == "soup":
                on, to, tick = _soup_fields(ho, f"player {i}'s soup", cook_time)
                if tick < cook_time:
                    raise StateDictError(f"player {i} holds a soup that is not ready (tick {tick})")
                held_soup[i] = (on, to)
    if tuple(pos[0]) == tuple(pos[1]):
        raise StateDictError(f"both players stand on {tuple(pos[0])}")

    obj = np.zeros((h, w), np.int32)
    s_on = np.zeros((h, w), np.int32)
    s_to = np.zeros((h, w), np.int32)
    s_tk = np.full((h, w), -1, np.int32)
    objects = d["objects"]
    if isinstance(objects, Mapping):
        objects = list(objects.values())
    if not isinstance(objects, Sequence):
        raise StateDictError(f"'objects' must be a list or dict, got {type(objects).__name__}")
    for k, ob in enumerate(objects):
        if not isinstance(ob, Mapping) or "name" not in ob or "position" not in ob:
            raise StateDictError(f"object {k} needs 'name' and 'position'")
        name = ob["name"]
        if name not in _NAME_TO_OBJ:
            raise StateDictError(f"object {k} has unknown name {name!r}")
        x, y = _xy(ob["position"], f"object {k} ({name}) position")
        if not (0 <= x < w and 0 <= y < h):
            raise StateDictError(f"object {k} ({name}) at {(x, y)} is off the grid")
        tile = terrain[y][x]
        if tile not in (_COUNTER, _POT):
            raise StateDictError(f"object {k} ({name}) at {(x, y)} is not on a counter or pot")
        if obj[y, x] != _NONE:
            raise StateDictError(f"two objects at {(x, y)}")
        if tile == _POT and name != "soup":
            raise StateDictError(f"object {k} at pot {(x, y)} is a {name}, not a soup")
        obj[y, x] = _NAME_TO_OBJ[name]
        if name == "soup":
            on, to, tick = _soup_fields(ob, f"object {k} (soup at {(x, y)})", cook_time)
            if tile == _COUNTER and tick < cook_time:
                raise StateDictError(f"soup on counter {(x, y)} is not ready (tick {tick})")
            if on + to == 0:
                raise StateDictError(f"soup at {(x, y)} has no ingredients")
            s_on[y, x], s_to[y, x], s_tk[y, x] = on, to, tick
    return dict(
        pos=pos,
        dir=dirs,
        held=held,
        held_soup=held_soup,
        obj=obj,
        soup_onions=s_on,
        soup_tomatoes=s_to,
        soup_tick=s_tk,
        time=np.int32(_timestep(d)),
    )


def _timestep(d: Mapping) -> int:
    t = d.get("timestep", 0) or 0
    if not isinstance(t, (int, np.integer)) or not 0 <= t < 2**31:
        raise StateDictError(f"timestep must be a non-negative int, got {t!r}")
    return int(t)


def state_from_arrays(fields: Mapping[str, np.ndarray]) -> State:
    """A :class:`State` (possibly batched along a leading axis) from numpy fields; counters start at 0."""
    batch = np.shape(fields["time"])
    return State(
        pos=jnp.asarray(fields["pos"], jnp.int32),
        dir=jnp.asarray(fields["dir"], jnp.int32),
        held=jnp.asarray(fields["held"], jnp.int32),
        held_soup=jnp.asarray(fields["held_soup"], jnp.int32),
        obj=jnp.asarray(fields["obj"], GRID_DTYPE),
        soup_onions=jnp.asarray(fields["soup_onions"], GRID_DTYPE),
        soup_tomatoes=jnp.asarray(fields["soup_tomatoes"], GRID_DTYPE),
        soup_tick=jnp.asarray(fields["soup_tick"], GRID_DTYPE),
        time=jnp.asarray(fields["time"], jnp.int32),
        event_counts=jnp.zeros(batch + (2, NUM_EVENTS), jnp.int32),
        sparse_return=jnp.zeros(batch, jnp.float32),
    )


def stack_state_arrays(items: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.stack([it[k] for it in items]) for k in items[0]}


def _terrain_np(layout: Layout) -> np.ndarray:
    return np.asarray(layout.terrain)


def state_from_dict(d: Mapping | str, params: EnvParams) -> State:
    """A jaxcook :class:`State` from a reference state dict (or a human-data ``state`` string)."""
    if isinstance(d, str):
        d = parse_state_string(d)
    return state_from_arrays(state_arrays_from_dict(d, _terrain_np(params.layout), int(params.cook_time)))


def _soup_dict(x: int, y: int, on: int, to: int, tick: int, cook_time: int, fmt: str) -> dict:
    if fmt == "2019":
        soup_type = "tomato" if to > 0 and on == 0 else "onion"
        return {"name": "soup", "position": [x, y], "state": [soup_type, on + to, max(tick, 0)]}
    ings = [{"name": "onion", "position": (x, y)}] * on + [{"name": "tomato", "position": (x, y)}] * to
    idle = tick < 0
    ready = (not idle) and tick >= cook_time
    return {
        "name": "soup",
        "position": (x, y),
        "_ingredients": [dict(i) for i in ings],
        "cooking_tick": tick,
        "is_cooking": (not idle) and not ready,
        "is_ready": ready,
        "is_idle": idle,
        "cook_time": -1 if idle else cook_time,
        "_cooking_tick": tick,
    }


_OBJ_TO_NAME = {v: k for k, v in _NAME_TO_OBJ.items()}


def state_to_dict(state: State, params: EnvParams, fmt: str = "current") -> dict:
    """A reference state dict (``fmt`` = ``"current"`` or ``"2019"``) from one (unbatched) state."""
    if fmt not in ("current", "2019"):
        raise ValueError(f"unknown state dict format {fmt!r}; use 'current' or '2019'")
    s = jax.tree.map(np.asarray, state)
    if s.pos.ndim != 2:
        raise ValueError(f"state_to_dict takes one state, got a batch of shape {s.pos.shape[:-2]}")
    cook_time = int(params.cook_time)
    pair = (lambda x, y: [x, y]) if fmt == "2019" else (lambda x, y: (x, y))
    players = []
    for i in range(2):
        x, y = int(s.pos[i, 0]), int(s.pos[i, 1])
        held = None
        code = int(s.held[i])
        if code == Obj.SOUP:
            held = _soup_dict(x, y, int(s.held_soup[i, 0]), int(s.held_soup[i, 1]), cook_time, cook_time, fmt)
        elif code != Obj.NONE:
            held = {"name": _OBJ_TO_NAME[code], "position": pair(x, y)}
        dx, dy = (int(v) for v in DIRECTIONS[int(s.dir[i])])
        players.append({"position": pair(x, y), "orientation": pair(dx, dy), "held_object": held})
    objects = []
    for y, x in zip(*np.nonzero(s.obj)):
        x, y, code = int(x), int(y), int(s.obj[y, x])
        if code == Obj.SOUP:
            on, to, tk = int(s.soup_onions[y, x]), int(s.soup_tomatoes[y, x]), int(s.soup_tick[y, x])
            objects.append(_soup_dict(x, y, on, to, tk, cook_time, fmt))
        else:
            objects.append({"name": _OBJ_TO_NAME[code], "position": pair(x, y)})
    if fmt == "2019":
        for p in players:  # the 2019 engine omits an empty hand's held_object
            if p["held_object"] is None:
                del p["held_object"]
        return {
            "players": players,
            "objects": {f"{o['position'][0]},{o['position'][1]}": o for o in objects},
            "order_list": None,
        }
    return {
        "players": players,
        "objects": objects,
        "bonus_orders": [],
        "all_orders": [{"ingredients": ("onion", "onion", "onion")}],
        "timestep": int(s.time),
    }
