"""Player-style features (the player-style study, ch. 4.1.1 and 5.1.1), one row per player per game.

One definition serves people and agents: :func:`step_counts` reads one step (the state before it, the joint
action, and the simulator's :class:`~jaxcook.env.types.StepInfo` of that step) and gives each player a vector
of per-step counters (:data:`COUNTERS`). Summed over a game they give :func:`raw_features`
(:data:`RAW_FEATURES`). For the human trials the steps are the recorded ones, each replayed through the
jaxcook transition to read its events (:func:`human_style_counts`); for agents the counters are summed inside
the game loop (:func:`play_style_counts`), so an agent lands in the same feature space as a person.

Counts are expressed per 100 steps (human trials are ~1,200 steps, rollouts 400), times as fractions of the
game. The features, per player:

* ``activity``: non-STAY actions per step (the study's button presses); ``interactivity``: INTERACTs per
  step; ``stress``: button presses per interaction; ``efficiency``: team points (engine units) per button press.
* ``hold_ingredient`` / ``hold_dish`` / ``hold_soup``: fraction of steps holding one; ``hold_object``: anything.
* ``grab_*`` / ``drop_*`` (per 100 steps): pickups of ingredients, dishes (from a dispenser or counter) and
  soups (plated from a pot or taken from a counter); ingredients, dishes and soups put down on a counter.
* ``next_to_partner``: fraction of steps standing next to the partner (Manhattan distance 1).
* ``plate_while_cooking``: dish pickups while some pot is cooking or ready (per 100 steps);
  ``actions_while_cooking``: button presses per step while some pot cooks.
* ``hand_in_points``: the player's own delivery points per 100 steps (engine units: 20 a soup).
* ``ingredient_in_pot``: ingredients put in a pot / ingredients put down anywhere (pot or counter).
* ``ingredient_hold_time``: mean steps an ingredient is held (steps holding one / ingredient pickups).
* ``empty_pot``: fraction of (step, pot) pairs with the pot empty (a team quantity: both players share it).
* ``dist_to_object``: mean cost (moves, turns and the INTERACT, from the layout's interact-cost table) from
  where the player stands to the nearest dispenser, pot, serving window or object lying on a counter.
* the study's aggregates (ch. 5.1.1): ``soup_delivery`` = soups delivered / soups put down (delivered or on a
  counter); ``put_down_efficiency`` = (soups delivered + ingredients potted) / everything put down;
  ``efficient_plate_grabbing`` = dish pickups while cooking / all dish pickups. Its two weighted sums,
  ``multitasking`` = 0.3 actions_while_cooking + 0.7 plate_while_cooking and ``insecure`` = next_to_partner +
  hold_object, add quantities of different units, so they are formed from the per-layout normalised
  features (:class:`StyleNormalizer`), as the study formed them from its rescaled ones.

Layouts differ (fig. 3.4), so features are normalised per layout: min-max over the people who played it
(:meth:`StyleNormalizer.fit`); agents are normalised with the people's ranges and may fall outside [0, 1].
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.loading import checkpoint_paths, env_spec, load_policies
from jaxcook.agents.play import play_with_stats
from jaxcook.agents.policy import BCPolicy, NetworkPolicy
from jaxcook.env import EnvParams, EnvSpec
from jaxcook.env.dynamics import transition
from jaxcook.env.interop import state_from_arrays
from jaxcook.env.layouts import UNREACHABLE, Tile, canonical_name
from jaxcook.env.types import Action, Event, Obj, State, StepInfo
from jaxcook.human.bc import load_bc
from jaxcook.human.data import load_human_data
from jaxcook.io.tables import load_table, save_table

COUNTERS = (
    "steps", "button", "interact", "hold_ingredient", "hold_dish", "hold_soup", "grab_ingredient", "grab_dish",
    "grab_soup", "drop_ingredient", "pot_ingredient", "drop_dish", "drop_soup", "deliver", "next_to_partner",
    "dish_while_cooking", "hand_in_points", "team_points", "pot_empty", "cooking", "button_while_cooking",
    "dist_to_object",
)
C = {name: i for i, name in enumerate(COUNTERS)}
NUM_COUNTERS = len(COUNTERS)

RAW_FEATURES = (
    "activity", "interactivity", "stress", "efficiency", "hold_ingredient", "hold_dish", "hold_soup", "hold_object",
    "grab_ingredient", "grab_dish", "grab_soup", "drop_ingredient", "drop_dish", "drop_soup", "next_to_partner",
    "plate_while_cooking", "actions_while_cooking", "hand_in_points", "ingredient_in_pot", "ingredient_hold_time",
    "empty_pot", "dist_to_object", "soup_delivery", "put_down_efficiency", "efficient_plate_grabbing",
)
#: the study's weighted sums, formed from normalised features: name -> ((feature, weight), ...)
AGGREGATES = {
    "multitasking": (("actions_while_cooking", 0.3), ("plate_while_cooking", 0.7)),
    "insecure": (("next_to_partner", 1.0), ("hold_object", 1.0)),
}
STYLE_FEATURES = RAW_FEATURES + tuple(AGGREGATES)
#: a game shorter than this is too short to say anything about a style
MIN_STEPS = 20


class StyleDataError(ValueError):
    """Input the style features cannot be computed from; the message names the problem."""


def _ev(info: StepInfo, *events) -> jax.Array:
    return sum(info.events[:, int(e)].astype(jnp.float32) for e in events)


def step_counts(state: State, actions: jax.Array, info: StepInfo, params: EnvParams) -> jax.Array:
    """float32 [2, NUM_COUNTERS]: what each player did in one step (``state`` is the state before it)."""
    f32 = jnp.float32
    terrain = params.layout.terrain
    is_pot = terrain == Tile.POT
    soup_in_pot = is_pot & (state.obj == Obj.SOUP)
    n_pots = jnp.maximum(jnp.sum(is_pot), 1).astype(f32)
    cooking = jnp.any(soup_in_pot & (state.soup_tick >= 0) & (state.soup_tick < params.cook_time))
    cooking_or_ready = jnp.any(soup_in_pot & (state.soup_tick >= 0))
    pot_empty = jnp.sum(is_pot & ~soup_in_pot) / n_pots
    held = state.held
    ingredient = (held == Obj.ONION) | (held == Obj.TOMATO)
    button = (actions != Action.STAY).astype(f32)
    dish_pickup = _ev(info, Event.DISH_PICKUP)
    # the nearest dispenser, pot, serving window or object on a counter, by the layout's interact cost
    target = ((terrain == Tile.ONION_DISPENSER) | (terrain == Tile.TOMATO_DISPENSER) | (terrain == Tile.DISH_DISPENSER)
              | is_pot | (terrain == Tile.SERVING) | ((terrain == Tile.COUNTER) & (state.obj != Obj.NONE)))
    x, y = state.pos[:, 0], state.pos[:, 1]
    cost = params.layout.interact_cost[y, x, state.dir].astype(jnp.int32)  # [2, H, W]
    dist = jnp.min(jnp.where(target[None], cost, UNREACHABLE), axis=(1, 2))
    dist = jnp.where(dist >= UNREACHABLE, 0, dist).astype(f32)
    adjacent = jnp.sum(jnp.abs(state.pos[0] - state.pos[1])) == 1
    cols = {
        "steps": jnp.ones((2,), f32),
        "button": button,
        "interact": (actions == Action.INTERACT).astype(f32),
        "hold_ingredient": ingredient.astype(f32),
        "hold_dish": (held == Obj.DISH).astype(f32),
        "hold_soup": (held == Obj.SOUP).astype(f32),
        "grab_ingredient": _ev(info, Event.ONION_PICKUP, Event.TOMATO_PICKUP),
        "grab_dish": dish_pickup,
        "grab_soup": _ev(info, Event.SOUP_PICKUP),
        "drop_ingredient": _ev(info, Event.ONION_DROP, Event.TOMATO_DROP),
        "pot_ingredient": _ev(info, Event.POTTING_ONION, Event.POTTING_TOMATO),
        "drop_dish": _ev(info, Event.DISH_DROP),
        "drop_soup": _ev(info, Event.SOUP_DROP),
        "deliver": _ev(info, Event.SOUP_DELIVERY),
        "next_to_partner": jnp.full((2,), adjacent, f32),
        "dish_while_cooking": dish_pickup * cooking_or_ready,
        "hand_in_points": info.sparse_by_player.astype(f32),
        "team_points": jnp.full((2,), jnp.sum(info.sparse_by_player), f32),
        "pot_empty": jnp.full((2,), pot_empty, f32),
        "cooking": jnp.full((2,), cooking, f32),
        "button_while_cooking": button * cooking,
        "dist_to_object": dist,
    }
    return jnp.stack([cols[name] for name in COUNTERS], axis=-1)


def _div(a, b):
    return jnp.where(b > 0, a / jnp.where(b > 0, b, 1.0), 0.0)


def raw_features(counts) -> jax.Array:
    """float32 [..., len(RAW_FEATURES)] from counters summed over a game [..., NUM_COUNTERS]."""
    c = {name: jnp.asarray(counts, jnp.float32)[..., i] for i, name in enumerate(COUNTERS)}
    steps = c["steps"]
    per100 = lambda name: _div(100.0 * c[name], steps)
    frac = lambda name: _div(c[name], steps)
    put_down = c["drop_ingredient"] + c["pot_ingredient"] + c["drop_dish"] + c["drop_soup"] + c["deliver"]
    f = {
        "activity": frac("button"),
        "interactivity": frac("interact"),
        "stress": _div(c["button"], c["interact"]),
        "efficiency": _div(c["team_points"], c["button"]),
        "hold_ingredient": frac("hold_ingredient"),
        "hold_dish": frac("hold_dish"),
        "hold_soup": frac("hold_soup"),
        "hold_object": _div(c["hold_ingredient"] + c["hold_dish"] + c["hold_soup"], steps),
        "grab_ingredient": per100("grab_ingredient"),
        "grab_dish": per100("grab_dish"),
        "grab_soup": per100("grab_soup"),
        "drop_ingredient": per100("drop_ingredient"),
        "drop_dish": per100("drop_dish"),
        "drop_soup": per100("drop_soup"),
        "next_to_partner": frac("next_to_partner"),
        "plate_while_cooking": per100("dish_while_cooking"),
        "actions_while_cooking": _div(c["button_while_cooking"], c["cooking"]),
        "hand_in_points": per100("hand_in_points"),
        "ingredient_in_pot": _div(c["pot_ingredient"], c["pot_ingredient"] + c["drop_ingredient"]),
        "ingredient_hold_time": _div(c["hold_ingredient"], c["grab_ingredient"]),
        "empty_pot": frac("pot_empty"),
        "dist_to_object": frac("dist_to_object"),
        "soup_delivery": _div(c["deliver"], c["deliver"] + c["drop_soup"]),
        "put_down_efficiency": _div(c["deliver"] + c["pot_ingredient"], put_down),
        "efficient_plate_grabbing": _div(c["dish_while_cooking"], c["grab_dish"]),
    }
    return jnp.stack([f[name] for name in RAW_FEATURES], axis=-1)


# ------------------------------------------------------------------------------------------ the tables

@dataclasses.dataclass
class StyleTable:
    """One row per player per game: who, where, the summed counters and the raw features (numpy)."""

    source: np.ndarray  # str [P]: "human:train", "human:test" or an agent's name
    layout: np.ndarray  # str [P]
    game: np.ndarray  # int64 [P]: the trial id (human data) or game index (rollouts)
    seat: np.ndarray  # int8 [P]
    score: np.ndarray  # float32 [P]: the game's team score (engine units)
    counts: np.ndarray  # float32 [P, NUM_COUNTERS]
    raw: np.ndarray  # float32 [P, len(RAW_FEATURES)]

    def __len__(self) -> int:
        return len(self.seat)

    @property
    def player(self) -> np.ndarray:
        """str [P]: one id per player-in-a-game, e.g. ``human:train/cramped_room/17/0``."""
        return np.asarray([f"{s}/{lay}/{g}/{t}"
                           for s, lay, g, t in zip(self.source, self.layout, self.game, self.seat)])

    def column(self, name: str) -> np.ndarray:
        if name in RAW_FEATURES:
            return self.raw[:, RAW_FEATURES.index(name)]
        if name in COUNTERS:
            return self.counts[:, COUNTERS.index(name)]
        raise KeyError(f"unknown style column {name!r}; features: {RAW_FEATURES}, counters: {COUNTERS}")

    def select(self, rows) -> StyleTable:
        return StyleTable(**{f.name: getattr(self, f.name)[rows] for f in dataclasses.fields(self)})

    @staticmethod
    def concat(tables: Sequence[StyleTable]) -> StyleTable:
        if not tables:
            raise StyleDataError("no style tables to join")
        return StyleTable(**{f.name: np.concatenate([getattr(t, f.name) for t in tables])
                             for f in dataclasses.fields(StyleTable)})

    def to_columns(self) -> dict[str, np.ndarray]:
        """Flat columns (for :func:`jaxcook.io.tables.save_table`)."""
        cols = {"source": self.source.astype(str), "layout": self.layout.astype(str), "game": self.game,
                "seat": self.seat, "score": self.score}
        cols |= {f"count_{n}": self.counts[:, i] for i, n in enumerate(COUNTERS)}
        cols |= {n: self.raw[:, i] for i, n in enumerate(RAW_FEATURES)}
        return cols

    @classmethod
    def from_columns(cls, cols: dict) -> StyleTable:
        missing = [k for k in ("source", "layout", "game", "seat", "score") if k not in cols]
        missing += [f"count_{n}" for n in COUNTERS if f"count_{n}" not in cols]
        if missing:
            raise StyleDataError(f"not a style table: missing column(s) {missing}")
        counts = np.stack([np.asarray(cols[f"count_{n}"], np.float32) for n in COUNTERS], -1)
        return cls(source=np.asarray(cols["source"]).astype(str), layout=np.asarray(cols["layout"]).astype(str),
                   game=np.asarray(cols["game"], np.int64), seat=np.asarray(cols["seat"], np.int8),
                   score=np.asarray(cols["score"], np.float32), counts=counts,
                   raw=np.asarray(raw_features(counts)))


def _check_steps(counts: np.ndarray, where: Sequence[str], min_steps: int) -> None:
    short = np.nonzero(counts[:, C["steps"]] < min_steps)[0]
    if len(short):
        i = int(short[0])
        raise StyleDataError(f"{where[i]} has {int(counts[i, C['steps']])} steps, too short for style features "
                             f"(at least {min_steps}; {len(short)} game(s) too short)")


@functools.partial(jax.jit, static_argnames="num_segments")
def replayed_counts(states: State, actions: jax.Array, segment: jax.Array, params: EnvParams, num_segments: int
                    ) -> tuple[jax.Array, jax.Array]:
    """Recorded steps (``states`` [N] before each step, ``actions`` int [N, 2]) replayed through the transition
    and summed per ``segment`` (int [N]; ids outside ``0..num_segments-1`` are dropped, e.g. padding):
    ``(counters float32 [S, 2, NUM_COUNTERS], events float32 [S, 2, NUM_EVENTS])``."""

    def one(s, a):
        _, info = transition(s, a, params)
        return step_counts(s, a, info, params), info.events.astype(jnp.float32)

    per_row, events = jax.vmap(one)(states, actions)  # [N, 2, C], [N, 2, E]
    return (jax.ops.segment_sum(per_row, segment, num_segments=num_segments),
            jax.ops.segment_sum(events, segment, num_segments=num_segments))


def human_style_counts(transitions, source: str = "human", rules: str = "2019",
                       min_steps: int = MIN_STEPS) -> StyleTable:
    """The style table of one layout's recorded trials (a :class:`~jaxcook.human.data.LayoutTransitions`):
    every recorded step is replayed through the jaxcook transition (jitted, vmapped over all rows) to read its
    events, and the per-step counters are summed per trial (``jax.ops.segment_sum``)."""
    return _style_counts([(source, transitions)], rules, min_steps)[0]


def _style_counts(parts: Sequence[tuple[str, object]], rules: str, min_steps: int) -> list[StyleTable]:
    """:func:`human_style_counts` of several recordings of one layout (e.g. both splits), their steps replayed
    in one call (one compiled program per layout, not per recording); one table per part, in order."""
    layout = canonical_name(parts[0][1].layout)
    if {canonical_name(t.layout) for _, t in parts} != {layout}:
        raise StyleDataError(f"recordings of several layouts in one replay: {[t.layout for _, t in parts]}")
    for source, t in parts:
        if len(t) == 0:
            raise StyleDataError(f"no recorded steps on {layout}" + (f" ({source})" if len(parts) > 1 else ""))
    ids, segments, offset = [], [], 0
    for _, t in parts:
        i, seg = np.unique(t.trial, return_inverse=True)
        ids.append(i)
        segments.append(seg + offset)
        offset += len(i)
    fields = parts[0][1].states.keys()
    states = {k: np.concatenate([t.states[k] for _, t in parts]) for k in fields}
    actions = np.concatenate([t.actions for _, t in parts])
    segment_ids = jnp.asarray(np.concatenate(segments), jnp.int32)
    counts = np.asarray(replayed_counts(state_from_arrays(states), jnp.asarray(actions), segment_ids,
                                        EnvSpec(layout, rules).params(), num_segments=offset)[0])
    tables, start = [], 0
    for (source, t), i, seg in zip(parts, ids, segments):
        score = np.zeros(len(i), np.float32)
        np.add.at(score, seg - start, t.rewards)
        table = _table(source, layout, i, counts[start:start + len(i)], score)
        _check_steps(table.counts, [f"{source} trial {g} on {layout}" for g in table.game], min_steps)
        tables.append(table)
        start += len(i)
    return tables


def _table(source: str, layout: str, games: np.ndarray, counts: np.ndarray, score: np.ndarray) -> StyleTable:
    """Rows (game, seat 0), (game, seat 1), ... from per-game counts [G, 2, C]."""
    g = len(games)
    flat = counts.reshape(g * 2, NUM_COUNTERS).astype(np.float32)
    return StyleTable(source=np.full(g * 2, source, dtype=object).astype(str),
                      layout=np.full(g * 2, layout).astype(str),
                      game=np.repeat(np.asarray(games, np.int64), 2), seat=np.tile(np.array([0, 1], np.int8), g),
                      score=np.repeat(np.asarray(score, np.float32), 2), counts=flat,
                      raw=np.asarray(raw_features(flat)))


def human_style_table(data, source: str | None = None, layouts: Sequence[str] | None = None,
                      rules: str = "2019", min_steps: int = MIN_STEPS) -> StyleTable:
    """Every player of every trial of a :class:`~jaxcook.human.data.HumanData` split (or chosen layouts)."""
    source = source or f"human:{data.split}"
    names = [canonical_name(x) for x in layouts] if layouts else list(data.layouts)
    return StyleTable.concat([human_style_counts(data[name], source, rules, min_steps) for name in names])


def human_styles(splits: Sequence[str] = ("train", "test"), data_dir=None, cache_dir=None) -> StyleTable:
    """Every player of the published human-data splits (see :func:`jaxcook.human.data.load_human_data`)."""

    data = [load_human_data(s, data_dir, cache_dir) for s in splits]
    by_layout: dict[str, list] = {}
    for d in data:  # each layout's recordings of every split, replayed together
        for name in d.layouts:
            by_layout.setdefault(name, []).append((f"human:{d.split}", d[name]))
    tables = {name: iter(_style_counts(parts, "2019", MIN_STEPS)) for name, parts in by_layout.items()}
    return StyleTable.concat([next(tables[name]) for d in data for name in d.layouts])  # split by split, as read


def play_style_counts(params: EnvParams, policy_a, params_a, policy_b, params_b, key, num_games: int,
                      seat_a: int, horizon: int = 400):
    """``(final states, counters float32 [games, 2, NUM_COUNTERS])`` of games between two policies (jit-able);
    the counters are summed inside the game loop, exactly as :func:`human_style_counts` sums recorded steps."""

    final, stats, _ = play_with_stats(params, policy_a, params_a, policy_b, params_b, key, num_games, seat_a,
                                      horizon, record=step_counts)
    return final, stats["record"]


def rollout_style_table(name: str, layout: str, final_sparse_return, counts, min_steps: int = MIN_STEPS) -> StyleTable:
    """A style table from :func:`play_style_counts`' output (``name`` labels the source, e.g. the agent pair)."""
    counts = np.asarray(counts, np.float32)
    games = np.arange(counts.shape[0])
    table = _table(name, canonical_name(layout), games, counts, np.asarray(final_sparse_return, np.float32))
    _check_steps(table.counts, [f"{name} game {g}" for g in table.game], min_steps)
    return table


def population_style_table(env_params, layout: str, policy, stacked_params, names: Sequence[str], key,
                           games: int, horizon: int = 400, partner=None, partner_params=None) -> StyleTable:
    """Every member of a population plays ``games`` games (vmapped over members and games): with itself, one
    row per seat; or, given a ``partner`` policy (e.g. a BC model of people), with that partner, half the
    games in each seat, one row per game for the member's own seat."""
    m = jax.tree.leaves(stacked_params)[0].shape[0]
    if len(names) != m:
        raise StyleDataError(f"{len(names)} names for {m} population members")
    if partner is None:
        def one(p, k):
            final, counts = play_style_counts(env_params, policy, p, policy, p, k, games, 0, horizon)
            return final.sparse_return, counts

        ret, counts = jax.jit(jax.vmap(one))(stacked_params, jax.random.split(key, m))
        return StyleTable.concat([rollout_style_table(str(nm), layout, ret[i], counts[i])
                                  for i, nm in enumerate(names)])
    half = max(1, games // 2)

    def with_partner(p, k):
        out = []
        for seat, ks in zip((0, 1), jax.random.split(k)):
            final, counts = play_style_counts(env_params, policy, p, partner, partner_params, ks, half, seat, horizon)
            out.append((final.sparse_return, counts[:, seat]))
        return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), *out)

    ret, counts = jax.jit(jax.vmap(with_partner))(stacked_params, jax.random.split(key, m))
    ret, counts = np.asarray(ret), np.asarray(counts)
    tables = []
    for i, nm in enumerate(names):
        flat = counts[i].astype(np.float32)
        t = StyleTable(source=np.full(2 * half, str(nm)), layout=np.full(2 * half, canonical_name(layout)),
                       game=np.arange(2 * half, dtype=np.int64), seat=np.repeat(np.array([0, 1], np.int8), half),
                       score=ret[i].astype(np.float32), counts=flat, raw=np.asarray(raw_features(flat)))
        _check_steps(t.counts, [f"{nm} game {g}" for g in t.game], MIN_STEPS)
        tables.append(t)
    return StyleTable.concat(tables)


def agent_style_table(run_dirs: Sequence[str], games: int, horizon: int | None = None, seed: int = 0,
                      partner_bc: str | None = None) -> StyleTable:
    """The final checkpoint of every seed in ``run_dirs``' populations, each playing with itself or, with
    ``partner_bc`` (a BC checkpoint), with that BC model (the agent's own rows only), in the env the agents were
    trained in (their env spec; ``horizon``: games of another length)."""

    names, stacked, net, meta = load_policies(checkpoint_paths(run_dirs, final_only=True))
    spec = env_spec(meta)
    horizon = spec.horizon if horizon is None else horizon
    params = spec.params()
    partner = partner_params = None
    if partner_bc:

        net_p, partner_params, meta_p = load_bc(partner_bc, layout=meta["layout"])
        partner = BCPolicy(net_p, obs=meta_p["obs"])
    return population_style_table(params, meta["layout"], NetworkPolicy(net, meta["obs"]), stacked, names,
                                  jax.random.PRNGKey(seed), games, horizon, partner, partner_params)


def save_style_table(table: StyleTable, path, metadata: dict) -> dict:
    """``<path>.csv`` / ``.npz`` / ``.json`` (see :func:`jaxcook.io.tables.save_table`)."""

    return save_table(table.to_columns(), path, {**metadata, "features": list(RAW_FEATURES),
                                                  "counters": list(COUNTERS)})


def load_style_table(path) -> tuple[StyleTable, dict]:

    try:
        cols, meta = load_table(path)
    except FileNotFoundError:
        raise StyleDataError(f"no style table at {path} (.npz); build it with cluster/features.py") from None
    return StyleTable.from_columns(cols), meta


# ------------------------------------------------------------------------------------------ normalising

@dataclasses.dataclass
class StyleNormalizer:
    """Per-layout min-max of each raw feature over the people who played the layout (fig. 3.4's argument)."""

    layouts: tuple[str, ...]
    lo: np.ndarray  # float32 [L, len(RAW_FEATURES)]
    hi: np.ndarray

    @classmethod
    def fit(cls, table: StyleTable) -> StyleNormalizer:
        if len(table) == 0:
            raise StyleDataError("cannot fit a normaliser on an empty style table")
        layouts = tuple(sorted(set(table.layout.tolist())))
        lo = np.stack([table.raw[table.layout == name].min(0) for name in layouts]).astype(np.float32)
        hi = np.stack([table.raw[table.layout == name].max(0) for name in layouts]).astype(np.float32)
        return cls(layouts=layouts, lo=lo, hi=hi)

    def transform(self, table: StyleTable) -> np.ndarray:
        """float32 [P, len(STYLE_FEATURES)]: normalised raw features, then the aggregates."""
        unknown = sorted(set(table.layout.tolist()) - set(self.layouts))
        if unknown:
            raise StyleDataError(f"no normalisation for layout(s) {unknown}; fitted on {list(self.layouts)}")
        idx = np.asarray([self.layouts.index(x) for x in table.layout])
        span = self.hi[idx] - self.lo[idx]
        norm = np.where(span > 0, (table.raw - self.lo[idx]) / np.where(span > 0, span, 1.0), 0.0)
        agg = [sum(w * norm[:, RAW_FEATURES.index(f)] for f, w in parts) for parts in AGGREGATES.values()]
        return np.concatenate([norm, np.stack(agg, -1)], -1).astype(np.float32)

    def to_json(self) -> dict:
        return {"layouts": list(self.layouts), "features": list(RAW_FEATURES), "lo": self.lo.tolist(),
                "hi": self.hi.tolist()}

    @classmethod
    def from_json(cls, d: dict) -> StyleNormalizer:
        if list(d.get("features", [])) != list(RAW_FEATURES):
            raise StyleDataError("the normaliser was fitted on another feature list; refit it")
        return cls(layouts=tuple(d["layouts"]), lo=np.asarray(d["lo"], np.float32), hi=np.asarray(d["hi"], np.float32))
