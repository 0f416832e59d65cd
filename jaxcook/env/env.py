"""The functional environment API: ``reset(key, params)`` and ``step(key, state, actions, params)``.

``Overcooked`` holds only static choices (which observation to compute and its dtype); everything that can
vary between envs of one batch is in :class:`~jaxcook.env.types.EnvParams` (layout arrays, rule set,
constants), so ``jax.vmap`` over params mixes layouts and constants in one compiled step.

    env = Overcooked(obs="lossless26")
    params = make_params("cramped_room")
    obs, state = env.reset(key, params)
    obs, state, reward, done, info = env.step(key, state, actions, params)

``step`` resets finished games itself (only those: the reset state is a few constant arrays, and the
observation is computed once, on the state that is returned); ``step_env`` is the bare transition.
``reward`` is the team's sparse reward of the step; per-player sparse and shaped rewards and the event log
are in ``info``. ``done`` is True on the step that reaches the horizon: always a *truncation* (the game never
terminates early, so there is no separate terminated flag), and
``info.final_state`` holds the pre-reset state of that step (``final_observation`` turns it into an
observation, for bootstrapping; unused, it costs nothing under jit).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxcook.env import featurize, observations
from jaxcook.env.dynamics import reset_state, transition
from jaxcook.env.layouts import Layout, LayoutSpec, build_layout, stack_layouts
from jaxcook.env.types import MAX_COOK_TIME, NUM_ACTIONS, EnvParams, Rules, State, StepInfo

#: name -> fn(state, params, dtype) -> [2, ...] observations of both players ("_fixed": reference bugs fixed)
OBSERVATIONS: dict[str, Callable] = {
    "lossless26": observations.lossless26,
    "lossless20": observations.lossless20,
    "lossless20_fixed": functools.partial(observations.lossless20, fixed=True),
    "featurized96": featurize.featurized96,
    "featurized62": featurize.featurized62,
    "featurized96_fixed": functools.partial(featurize.featurized96, fixed=True),
    "featurized62_fixed": functools.partial(featurize.featurized62, fixed=True),
}

_RULES = {"2019": Rules.R2019, "interact": Rules.INTERACT}
_PARAM_FIELDS = {f.name for f in dataclasses.fields(EnvParams)} - {"layout"}


def make_params(
    layout: str | Sequence[str] | LayoutSpec | Layout = "cramped_room", rules: str = "2019", **overrides
) -> EnvParams:
    """Parameters for one layout (a classic name in either naming scheme, grid text, or a built Layout).

    ``rules``: ``"2019"`` (default) or ``"interact"``. ``overrides``: any other :class:`EnvParams` field,
    e.g. ``cook_time=10, horizon=200``.
    """
    if rules not in _RULES:
        raise ValueError(f"unknown rule set {rules!r}; use one of {sorted(_RULES)}")
    unknown = set(overrides) - _PARAM_FIELDS
    if unknown:
        raise ValueError(f"unknown EnvParams field(s) {sorted(unknown)}; known: {sorted(_PARAM_FIELDS)}")
    lay = layout if isinstance(layout, Layout) else build_layout(layout)
    params = EnvParams(layout=lay, rules=jnp.int32(_RULES[rules]))
    fields = {}
    for name, value in overrides.items():
        ref = getattr(params, name)
        fields[name] = jnp.asarray(value, dtype=ref.dtype)
    params = params.replace(**fields)
    if not 1 <= int(params.cook_time) <= MAX_COOK_TIME:
        raise ValueError(f"cook_time must be in 1..{MAX_COOK_TIME} (int8 cook ticks), got {int(params.cook_time)}")
    if int(params.horizon) < 1:
        raise ValueError(f"horizon must be >= 1, got {int(params.horizon)}")
    return params


def make_batched_params(layouts: Sequence[str | Layout], rules: str | Sequence[str] = "2019", **overrides):
    """Stacked params for a batch that mixes layouts (padded to a common size): leading axis = len(layouts)."""
    built = [lay if isinstance(lay, Layout) else build_layout(lay) for lay in layouts]
    stacked = stack_layouts(built)
    rule_list = [rules] * len(built) if isinstance(rules, str) else list(rules)
    if len(rule_list) != len(built):
        raise ValueError(f"got {len(rule_list)} rule sets for {len(built)} layouts; give one, or one per layout")
    per = [make_params(jax.tree.map(lambda x, i=i: x[i], stacked), r, **overrides) for i, r in enumerate(rule_list)]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *per)


@struct.dataclass
class AutoResetInfo(StepInfo):
    final_state: State  # the state this step reached, before the reset (use it for bootstrapping)


def check_actions(actions: jax.Array) -> None:
    """Raise ValueError for a joint action of the wrong shape, dtype or (when concrete) range."""
    shape = np.shape(actions)
    if len(shape) == 0 or shape[-1] != 2:
        raise ValueError(f"a joint action has shape (..., 2) (player 0, player 1); got shape {shape}")
    dtype = jnp.asarray(actions).dtype if not isinstance(actions, jax.core.Tracer) else actions.dtype
    if not jnp.issubdtype(dtype, jnp.integer):
        raise ValueError(f"actions must be integers 0..{NUM_ACTIONS - 1}, got dtype {dtype}")
    if not isinstance(actions, jax.core.Tracer):
        a = np.asarray(actions)
        if a.size and (a.min() < 0 or a.max() >= NUM_ACTIONS):
            bad = a[(a < 0) | (a >= NUM_ACTIONS)]
            raise ValueError(f"actions must be in 0..{NUM_ACTIONS - 1} (N, S, E, W, STAY, INTERACT); got {bad[:5]}")


@dataclasses.dataclass(frozen=True)
class Overcooked:
    """Static environment choices; methods are pure functions of (key, state, actions, params)."""

    obs: str = "lossless26"
    obs_dtype: type = jnp.int8  # small integers in every encoding (featurized deltas are within +-W)
    # draw start cells (distinct floor cells) and orientations at random; the reference's own option draws
    # cells only (both face north); off by default: the fixed start cells of the layout
    random_start: bool = False

    num_agents: ClassVar[int] = 2
    num_actions: ClassVar[int] = NUM_ACTIONS

    def __post_init__(self):
        if self.obs not in OBSERVATIONS:
            raise ValueError(f"unknown observation {self.obs!r}; choose from {sorted(OBSERVATIONS)}")

    def observe(self, state: State, params: EnvParams) -> jax.Array:
        """Observations of both players, stacked on a leading axis of size 2."""
        return OBSERVATIONS[self.obs](state, params, dtype=self.obs_dtype)

    def reset(self, key: jax.Array, params: EnvParams) -> tuple[jax.Array, State]:
        state = reset_state(key, params, self.random_start)
        return self.observe(state, params), state

    def step_env(self, state: State, actions: jax.Array, params: EnvParams):
        """The bare transition: (state, info). No reset, no observation."""
        check_actions(actions)
        if np.shape(actions) != (2,):
            raise ValueError(f"step takes one joint action of shape (2,); vmap for batches, got {np.shape(actions)}")
        return transition(state, jnp.asarray(actions), params)

    def step(self, key: jax.Array, state: State, actions: jax.Array, params: EnvParams):
        """One step with auto-reset of a finished game: (obs, state, reward, done, info)."""
        next_state, info = self.step_env(state, actions, params)
        done = next_state.time >= params.horizon
        fresh = reset_state(key, params, self.random_start)
        out_state = jax.tree.map(lambda r, n: jnp.where(done, r, n), fresh, next_state)
        obs = self.observe(out_state, params)
        reward = jnp.sum(info.sparse_by_player)
        info = AutoResetInfo(
            **{f.name: getattr(info, f.name) for f in dataclasses.fields(StepInfo)}, final_state=next_state
        )
        return obs, out_state, reward, done, info

    def step_with_final_observation(self, key: jax.Array, state: State, actions: jax.Array, params: EnvParams):
        """:meth:`step` and :meth:`final_observation` of its info together: ``(obs, state, reward, done, info,
        final_obs)``, the same values. With the fixed start cells the start state and its observation do not
        depend on the key, so a finished game is reset by selecting them and the one observation computed is the
        reached state's (a program holds one observation function instead of three: the cheaper choice wherever
        both observations are needed, e.g. a trainer bootstrapping at the horizon)."""
        if self.random_start:
            obs, out_state, reward, done, info = self.step(key, state, actions, params)
            return obs, out_state, reward, done, info, self.final_observation(info, params)
        next_state, info = self.step_env(state, actions, params)
        done = next_state.time >= params.horizon
        final_obs = self.observe(next_state, params)
        start_obs, start = self.reset(key, params)  # constants: the key is unused without random_start
        out_state = jax.tree.map(lambda r, n: jnp.where(done, r, n), start, next_state)
        obs = jnp.where(done, start_obs, final_obs)
        info = AutoResetInfo(
            **{f.name: getattr(info, f.name) for f in dataclasses.fields(StepInfo)}, final_state=next_state
        )
        return obs, out_state, jnp.sum(info.sparse_by_player), done, info, final_obs

    def final_observation(self, info: AutoResetInfo, params: EnvParams) -> jax.Array:
        """Observation of the pre-reset state of a step (compute it only where you need it)."""
        return self.observe(info.final_state, params)
