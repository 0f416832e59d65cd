"""Gymnasium faces of jaxcook (``pip install jaxcook[gymnasium]``): numpy in, numpy out.

* :class:`OvercookedGymEnv`: one game, both players controlled: the action is the joint action
  (``MultiDiscrete([6, 6])``: player 0, player 1), the observation both players' (``[2, ...]``), the reward the
  team's sparse reward. Games end only at the horizon: ``truncated`` is True there, ``terminated`` never.
* :class:`OvercookedVectorEnv`: ``num_envs`` games stepped together on the batched engine, finished games reset
  in the same step (``autoreset_mode = SAME_STEP``: ``infos["final_obs"]`` holds the observation a game ended
  on, masked by ``infos["_final_obs"]``).

    env = OvercookedGymEnv("cramped_room", obs="featurized96", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([4, 5]))
    frame = env.render()                                # uint8 [H * 32, W * 32, 3], jaxcook's renderer

Seeding: ``reset(seed=s)`` seeds the game's random draws (random start cells with ``random_start=True``) from
Gymnasium's own ``np_random``, so the same seed and actions give the same games. Info per step: each player's
sparse and shaped reward and the time step. An action out of range raises :class:`~jaxcook.compat.core.FaceError`
(a ``ValueError``) naming it.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as e:  # the face is an optional extra
    raise ImportError(f"jaxcook.compat.gymnasium_env needs gymnasium ({e}): pip install 'jaxcook[gymnasium]'") from None

from jaxcook.compat.core import FaceError, NumpyGame, NumpyGames, key_from, obs_bounds
from jaxcook.env.types import NUM_ACTIONS

_RENDER_MODES = ["rgb_array", "ansi"]


def _obs_space(obs: str, shape, dtype) -> spaces.Box:
    low, high = obs_bounds(obs)
    return spaces.Box(low=low, high=high, shape=tuple(shape), dtype=dtype)


class OvercookedGymEnv(gym.Env):
    """One jaxcook game as a Gymnasium ``Env`` (see the module docstring). ``layout``, ``rules`` and further
    :class:`~jaxcook.env.EnvParams` fields (``horizon=200``, ...) are :func:`~jaxcook.env.make_params`'s."""

    metadata = {"render_modes": _RENDER_MODES, "render_fps": 5}

    def __init__(self, layout="cramped_room", rules: str = "2019", obs: str = "featurized96",
                 obs_dtype=np.float32, random_start: bool = False, render_mode: str | None = None,
                 **overrides):
        if render_mode is not None and render_mode not in _RENDER_MODES:
            raise FaceError(f"render_mode must be one of {_RENDER_MODES} or None, got {render_mode!r}")
        self.game = NumpyGame(layout, rules, obs, obs_dtype, random_start, **overrides)
        self.render_mode = render_mode
        self.observation_space = _obs_space(obs, (2, *self.game.obs_shape), self.game.obs_dtype)
        self.action_space = spaces.MultiDiscrete([NUM_ACTIONS, NUM_ACTIONS])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs = self.game.reset(key_from(self.np_random))
        return obs, {"timestep": 0}

    def step(self, action):
        obs, reward, truncated, info = self.game.step(action)
        return obs, reward, False, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array' or 'ansi'")
            return None
        return self.game.render(self.render_mode)

    @property
    def state(self):
        """The game's jaxcook :class:`~jaxcook.env.State` (for :mod:`jaxcook.env.interop`, the renderer)."""
        return self.game.state


class OvercookedVectorEnv(VectorEnv):
    """``num_envs`` jaxcook games of one layout as a Gymnasium ``VectorEnv`` (see the module docstring): the
    batch-minor engine for ``obs="lossless26"``, the vmapped engine for the featurized observations."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, layout="cramped_room", rules: str = "2019", obs: str = "featurized96",
                 obs_dtype=np.float32, random_start: bool = False, render_mode: str | None = None,
                 **overrides):
        if render_mode not in (None, "rgb_array"):
            raise FaceError(f"render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.games = NumpyGames(num_envs, layout, rules, obs, obs_dtype, random_start, **overrides)
        self.num_envs = self.games.n
        self.render_mode = render_mode
        self.single_observation_space = _obs_space(obs, (2, *self.games.obs_shape), self.games.obs_dtype)
        self.single_action_space = spaces.MultiDiscrete([NUM_ACTIONS, NUM_ACTIONS])
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._key = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)  # seeds self.np_random
        self._key, k = jax.random.split(key_from(self.np_random))
        return self.games.reset(k), {}

    def step(self, actions):
        if self._key is None:
            raise FaceError("step() before reset(): call reset() first")
        self._key, k = jax.random.split(self._key)
        obs, reward, truncated, info = self.games.step(k, actions)
        return obs, reward, np.zeros(self.num_envs, bool), truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without a render_mode: make the env with render_mode='rgb_array'")
            return None
        return tuple(self.games.render(i) for i in range(self.num_envs))
