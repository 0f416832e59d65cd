"""What the numpy faces (PettingZoo, Gymnasium) share: one game or a batch of games with jitted reset and step,
numpy in and out, seeded from a numpy generator, actions checked with a one-line error, and the bounds of each
observation for the spaces."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.env import BatchedOvercooked, Overcooked, make_params, to_batch_major
from jaxcook.env.env import OBSERVATIONS
from jaxcook.env.render import render_rgb, render_text
from jaxcook.env.types import NUM_ACTIONS

AGENTS = ("agent_0", "agent_1")
ACTION_NAMES = "N, S, E, W, STAY, INTERACT"


class FaceError(ValueError):
    """Bad input to a face (an action out of range, a step after the game ended); the message says which."""


def obs_bounds(obs: str) -> tuple[float, float]:
    """(low, high) of every entry of an observation: the lossless grids hold small counts and cook times >= 0;
    the featurized vectors also hold signed offsets (within the grid's size, below 128)."""
    if obs not in OBSERVATIONS:
        raise FaceError(f"unknown observation {obs!r}; choose from {sorted(OBSERVATIONS)}")
    return (0.0, 127.0) if obs.startswith("lossless") else (-128.0, 127.0)


def check_joint(action, batch: int | None = None) -> np.ndarray:
    """A joint action (or ``[batch, 2]`` of them) as int32, or FaceError naming what is wrong with it."""
    a = np.asarray(action)
    want = (2,) if batch is None else (batch, 2)
    if a.shape != want:
        raise FaceError(f"expected actions of shape {want} (player 0, player 1), got shape {a.shape}")
    if a.dtype.kind not in "iu":
        if a.dtype.kind == "f" and np.all(a == np.round(a)):
            a = a.astype(np.int64)
        else:
            raise FaceError(f"actions must be integers 0..{NUM_ACTIONS - 1}, got {a.dtype} {a.ravel()[:4]}")
    bad = (a < 0) | (a >= NUM_ACTIONS)
    if bad.any():
        raise FaceError(f"action out of range: {a[bad].ravel()[:4].tolist()}; actions are 0..{NUM_ACTIONS - 1} "
                        f"({ACTION_NAMES})")
    return a.astype(np.int32)


class NumpyGame:
    """One game: ``reset(key)`` and ``step(key, actions)`` on jitted jaxcook functions, numpy out. The state
    stays a jax pytree (``self.state``), so ``render`` and :mod:`jaxcook.env.interop` read it as it is."""

    def __init__(self, layout="cramped_room", rules: str = "2019", obs: str = "featurized96",
                 obs_dtype=np.float32, random_start: bool = False, **overrides):
        self.obs_name = obs
        self.obs_dtype = np.dtype(obs_dtype)
        self.env = Overcooked(obs=obs, random_start=random_start)
        self.params = make_params(layout, rules, **overrides)
        self.horizon = int(self.params.horizon)
        self._reset = jax.jit(self.env.reset)
        self._step = jax.jit(self._step_fn)
        self.state = None
        self.obs_shape = tuple(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0), self.params)[0].shape[1:])

    def _step_fn(self, state, actions):
        new, info = self.env.step_env(state, actions, self.params)
        return new, self.env.observe(new, self.params), info

    def reset(self, key) -> np.ndarray:
        obs, self.state = self._reset(key, self.params)
        return np.asarray(obs, self.obs_dtype)

    def step(self, actions) -> tuple[np.ndarray, float, bool, dict]:
        """(obs [2, ...], team sparse reward, truncated at the horizon, info). The game never ends early."""
        if self.state is None:
            raise FaceError("step() before reset(): call reset() first")
        if int(self.state.time) >= self.horizon:
            raise FaceError(f"the game ended at its horizon ({self.horizon} steps): call reset() to play again")
        self.state, obs, info = self._step(self.state, jnp.asarray(check_joint(actions)))
        sparse = np.asarray(info.sparse_by_player, np.float32)
        done = bool(int(self.state.time) >= self.horizon)
        return np.asarray(obs, self.obs_dtype), float(sparse.sum()), done, {
            "sparse_by_player": sparse, "shaped_by_player": np.asarray(info.shaped_by_player, np.float32),
            "timestep": int(self.state.time)}

    def render(self, mode: str = "rgb_array", tile_px: int = 32):
        if self.state is None:
            raise FaceError("render() before reset(): there is no game yet")
        return render_rgb(self.state, self.params, tile_px) if mode == "rgb_array" else render_text(self.state,
                                                                                                    self.params)


class NumpyGames:
    """``n`` games of one layout stepped together, finished games reset in the same step: the batch-minor engine
    (:class:`~jaxcook.env.BatchedOvercooked`) for the lossless26 grid, ``vmap`` of the per-game engine for the
    other observations. Numpy out, env axis first."""

    def __init__(self, n: int, layout="cramped_room", rules: str = "2019", obs: str = "featurized96",
                 obs_dtype=np.float32, random_start: bool = False, **overrides):
        if int(n) < 1:
            raise FaceError(f"the number of games must be >= 1, got {n}")
        self.n = int(n)
        self.obs_name = obs
        self.obs_dtype = np.dtype(obs_dtype)
        self.params = make_params(layout, rules, **overrides)
        self.horizon = int(self.params.horizon)
        self.batched = obs == "lossless26"
        if self.batched:
            env = BatchedOvercooked(obs=obs, random_start=random_start)

            def reset(key):
                obs, state = env.reset(jax.random.split(key, self.n), self.params)
                return jnp.moveaxis(obs, -1, 0), state

            def step(key, state, actions):
                obs, state, reward, done, info = env.step(key, state, actions.T, self.params)
                final = env.final_observation(info, self.params)
                info = to_batch_major(info.replace(final_state=()))
                return jnp.moveaxis(obs, -1, 0), state, reward, done, info, jnp.moveaxis(final, -1, 0)
        else:
            env = Overcooked(obs=obs, random_start=random_start)

            def reset(key):
                return jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, self.n), self.params)

            def step(key, state, actions):
                out = jax.vmap(env.step_with_final_observation, in_axes=(0, 0, 0, None))(
                    jax.random.split(key, self.n), state, actions, self.params)
                obs, state, reward, done, info, final = out
                return obs, state, reward, done, info.replace(final_state=()), final
        self._reset, self._step = jax.jit(reset), jax.jit(step)
        self.state = None
        self.obs_shape = tuple(jax.eval_shape(reset, jax.random.PRNGKey(0))[0].shape[2:])

    def reset(self, key) -> np.ndarray:
        obs, self.state = self._reset(key)
        return np.asarray(obs, self.obs_dtype)

    def step(self, key, actions):
        """(obs [n, 2, ...], reward [n], truncated [n], info); a finished game's obs is its next game's first,
        ``info["final_obs"]`` the one it ended on."""
        if self.state is None:
            raise FaceError("step() before reset(): call reset() first")
        obs, self.state, reward, done, info, final = self._step(key, self.state,
                                                                jnp.asarray(check_joint(actions, self.n)))
        done = np.asarray(done)
        return np.asarray(obs, self.obs_dtype), np.asarray(reward, np.float32), done, {
            "sparse_by_player": np.asarray(info.sparse_by_player, np.float32),
            "shaped_by_player": np.asarray(info.shaped_by_player, np.float32),
            "final_obs": np.asarray(final, self.obs_dtype), "_final_obs": done}

    def game_state(self, i: int):
        """Game ``i``'s state as one (batch-free) :class:`~jaxcook.env.State`."""
        axis = -1 if self.batched else 0
        return jax.tree.map(lambda x: jnp.take(x, i, axis=axis), self.state)

    def render(self, i: int = 0, tile_px: int = 32) -> np.ndarray:
        return render_rgb(self.game_state(i), self.params, tile_px)


def key_from(np_random: np.random.Generator) -> jax.Array:
    """A jax key drawn from a numpy generator (the faces' ``np_random``, seeded by ``reset(seed=...)``)."""
    return jax.random.PRNGKey(int(np_random.integers(0, 2**31 - 1)))
