"""A JaxMARL face of jaxcook: :class:`JaxMARLOvercooked` has JaxMARL's ``MultiAgentEnv`` interface and is
jax-native (no jaxmarl import: code written against JaxMARL runs on it, jitted and vmapped as it runs JaxMARL's own
Overcooked).

    env = make("overcooked", layout="cramped_room")           # or JaxMARLOvercooked(...)
    obs, state = env.reset(key)                               # {"agent_0": [H, W, 26] uint8, "agent_1": ...}
    obs, state, rewards, dones, infos = env.step(key, state, {"agent_0": a0, "agent_1": a1})

* ``agents`` (``["agent_0", "agent_1"]``, seat 0 and seat 1), ``num_agents``, ``observation_space(agent)`` /
  ``action_space(agent)`` (jittable ``Box`` / ``Discrete`` with ``sample(key)`` and ``contains(x)``, as JaxMARL's),
  ``observation_spaces`` / ``action_spaces``, ``num_actions``, ``name``, ``get_obs``, ``get_avail_actions``.
* ``rewards``: the team's sparse reward for both agents (as JaxMARL's Overcooked); ``infos["shaped_reward"]`` each
  agent's own shaped reward (potting an onion, a useful dish pickup, a soup pickup: the 2019 values), as JaxMARL
  reports it. ``dones``: True for every agent and ``"__all__"`` on the step that reaches ``max_steps`` (400).
* Auto-reset as JaxMARL's ``MultiAgentEnv.step`` does it: the key is split into a step key and a reset key, the
  step is taken (``step_env``), and where ``dones["__all__"]`` the state and observations are those of
  ``reset(key_reset)`` (or of ``reset_state``, if given).
* ``obs="jaxmarl26"`` (default): JaxMARL's 26-channel array layout, ``uint8 [H, W, 26]`` (row = y), the channels
  in its order (which is the reference engine's ``lossless_state_encoding``); the values are the reference's, e.g.
  the pot's remaining cook time counts ``cook_time - tick`` where JaxMARL's own env counts 19..0. Any of jaxcook's
  observations instead (``"lossless26"``: ``[W, H, 26]``, ``"featurized96"``, ...; int8).
* The rules are the 2019 engine's (``rules="2019"``: a pot cooks when its 3rd onion goes in) or ``"interact"``;
  the game is jaxcook's, exact to the reference engine (JaxMARL's own Overcooked is not: e.g. its plate-pickup
  shaped reward never fires, and its start cells and orientations differ).

JaxMARL's IPPO baseline runs on it with only the line that builds the env changed
(``benchmarks/peers/jaxmarl_ippo_script.py``, ``docs/benchmarks.md``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.env import Overcooked, make_params
from jaxcook.env.env import OBSERVATIONS
from jaxcook.env.layouts import canonical_name
from jaxcook.env.observations import lossless26
from jaxcook.env.types import NUM_ACTIONS

AGENTS = ("agent_0", "agent_1")


class Discrete:
    """JaxMARL's (gymnax's) jittable discrete space: ``n`` categories, ``shape == ()``."""

    def __init__(self, num_categories: int, dtype=jnp.int32):
        self.n, self.shape, self.dtype = int(num_categories), (), dtype

    def sample(self, rng):
        return jax.random.randint(rng, shape=self.shape, minval=0, maxval=self.n).astype(self.dtype)

    def contains(self, x):
        return jnp.logical_and(x >= 0, x < self.n)


class Box:
    """JaxMARL's (gymnax's) jittable box space."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.low, self.high, self.shape, self.dtype = low, high, tuple(shape), dtype

    def sample(self, rng):
        return jax.random.uniform(rng, shape=self.shape, minval=self.low, maxval=self.high).astype(self.dtype)

    def contains(self, x):
        return jnp.logical_and(jnp.all(x >= self.low), jnp.all(x <= self.high))


def jaxmarl26(state, params, dtype=jnp.uint8):
    """Both players' 26-channel grids in JaxMARL's array layout ``[2, H, W, 26]`` (jaxcook's ``lossless26``,
    ``[2, W, H, 26]``, with x and y swapped)."""
    return jnp.swapaxes(lossless26(state, params, dtype=jnp.int8), 1, 2).astype(dtype)


class JaxMARLOvercooked:
    """jaxcook's Overcooked behind JaxMARL's ``MultiAgentEnv`` interface (see the module docstring)."""

    def __init__(self, layout="cramped_room", rules: str = "2019", obs: str = "jaxmarl26", max_steps: int = 400,
                 random_reset: bool = False, **overrides):
        if obs != "jaxmarl26" and obs not in OBSERVATIONS:
            raise ValueError(f"unknown observation {obs!r}; choose 'jaxmarl26' or one of {sorted(OBSERVATIONS)}")
        if hasattr(layout, "keys") and "wall_idx" in layout:  # a JaxMARL layout dict (overcooked_layouts[...])
            layout = grid_from_jaxmarl_layout(layout)
        elif isinstance(layout, str) and "\n" not in layout:
            layout = canonical_name(_JAXMARL_NAMES.get(layout, layout))
        self.layout_name = layout if isinstance(layout, str) and "\n" not in layout else "custom"

        self.params = make_params(layout, rules, horizon=max_steps, **overrides)
        self.max_steps = int(max_steps)
        self.random_reset = bool(random_reset)
        self.obs_name = obs
        self._env = Overcooked(obs="lossless26" if obs == "jaxmarl26" else obs, random_start=self.random_reset)
        self.num_agents = 2
        self.agents = list(AGENTS)
        self.height, self.width = self.params.layout.shape
        shape = tuple(jax.eval_shape(lambda k: self._observe_both(self._env.reset(k, self.params)[1]),
                                     jax.random.PRNGKey(0)).shape[1:])
        dtype = jnp.uint8 if obs == "jaxmarl26" else self._env.obs_dtype
        low, high = (0, 255) if obs == "jaxmarl26" else (-128, 127)
        self.obs_shape = shape
        self.observation_spaces = {a: Box(low, high, shape, dtype) for a in self.agents}
        self.action_spaces = {a: Discrete(NUM_ACTIONS, dtype=jnp.uint32) for a in self.agents}
        self._reset_jit, self._step_jit = jax.jit(self._reset), jax.jit(self._step)

    # ---- the MultiAgentEnv interface
    def _observe_both(self, state):
        if self.obs_name == "jaxmarl26":
            return jaxmarl26(state, self.params)
        return self._env.observe(state, self.params)

    def get_obs(self, state) -> dict:
        both = self._observe_both(state)
        return {a: both[i] for i, a in enumerate(self.agents)}

    def reset(self, key):
        """(obs dict, state) of a new game (jitted, as JaxMARL's ``reset`` is)."""
        return self._reset_jit(key)

    def _reset(self, key):
        _, state = self._env.reset(key, self.params)
        return self.get_obs(state), state

    def step_env(self, key, state, actions: dict):
        """One transition without reset: (obs, state, rewards, dones, infos)."""
        joint = jnp.stack([jnp.asarray(actions[a]) for a in self.agents]).astype(jnp.int32)
        joint = jnp.clip(joint, 0, NUM_ACTIONS - 1)  # traced actions cannot be checked; keep them in range
        state, info = self._env.step_env(state, joint, self.params)
        done = state.time >= self.max_steps
        reward = jnp.sum(info.sparse_by_player)
        rewards = {a: reward for a in self.agents}
        dones = {a: done for a in self.agents} | {"__all__": done}
        infos = {"shaped_reward": {a: info.shaped_by_player[i] for i, a in enumerate(self.agents)}}
        return jax.lax.stop_gradient(self.get_obs(state)), jax.lax.stop_gradient(state), rewards, dones, infos

    def step(self, key, state, actions: dict, reset_state=None):
        """JaxMARL's step: ``step_env`` then, where ``dones["__all__"]``, the reset's state and observations
        (jitted, as JaxMARL's ``step`` is; concrete actions are checked first)."""
        _check_actions(actions, self.agents)
        return self._step_jit(key, state, actions, reset_state)

    def _step(self, key, state, actions: dict, reset_state=None):
        key, key_reset = jax.random.split(key)
        obs_st, states_st, rewards, dones, infos = self.step_env(key, state, actions)
        if reset_state is None:
            obs_re, states_re = self._reset(key_reset)
        else:
            states_re, obs_re = reset_state, self.get_obs(reset_state)
        states = jax.tree.map(lambda x, y: jax.lax.select(dones["__all__"], x, y), states_re, states_st)
        obs = jax.tree.map(lambda x, y: jax.lax.select(dones["__all__"], x, y), obs_re, obs_st)
        return obs, states, rewards, dones, infos

    def observation_space(self, agent: str):
        return self.observation_spaces[agent]

    def action_space(self, agent: str):
        return self.action_spaces[agent]

    def get_avail_actions(self, state) -> dict:
        return {a: jnp.ones((NUM_ACTIONS,), jnp.bool_) for a in self.agents}

    def is_terminal(self, state):
        return state.time >= self.max_steps

    @property
    def name(self) -> str:
        return "Overcooked"

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    @property
    def agent_classes(self) -> dict:
        return {"agent": list(self.agents)}


#: JaxMARL's names of the five layouts (its overcooked_layouts keys) -> jaxcook's
_JAXMARL_NAMES = {"asymm_advantages": "asymmetric_advantages", "coord_ring": "coordination_ring",
                  "forced_coord": "forced_coordination", "counter_circuit": "counter_circuit",
                  "cramped_room": "cramped_room"}


def grid_from_jaxmarl_layout(d) -> list[str]:
    """Grid rows (the reference's characters) of a JaxMARL layout dict: its walls, pots, dispensers, serving
    cells and start cells (``agent_idx``; JaxMARL's own, which differ from the 2019 layouts' on some layouts)."""
    h, w = int(d["height"]), int(d["width"])
    grid = [[" "] * w for _ in range(h)]
    for key, ch in (("wall_idx", "X"), ("goal_idx", "S"), ("plate_pile_idx", "D"), ("onion_pile_idx", "O"),
                    ("pot_idx", "P")):
        for i in np.asarray(d[key]).ravel():
            grid[int(i) // w][int(i) % w] = ch
    for k, i in enumerate(np.asarray(d["agent_idx"]).ravel()):
        grid[int(i) // w][int(i) % w] = str(k + 1)
    return ["".join(row) for row in grid]


def _check_actions(actions, agents) -> None:
    if not isinstance(actions, dict) or set(agents) - set(actions):
        got = sorted(actions) if isinstance(actions, dict) else type(actions).__name__
        raise ValueError(f"step takes a dict of actions keyed {list(agents)}, got {got}")
    for a in agents:
        v = actions[a]
        if isinstance(v, jax.core.Tracer):
            continue
        arr = np.asarray(v)
        if arr.dtype.kind not in "iu":
            raise ValueError(f"{a}: actions must be integers 0..{NUM_ACTIONS - 1}, got dtype {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() >= NUM_ACTIONS):
            raise ValueError(f"{a}: action out of range: {arr[(arr < 0) | (arr >= NUM_ACTIONS)][:4].tolist()}; "
                             f"actions are 0..{NUM_ACTIONS - 1} (N, S, E, W, STAY, INTERACT)")


def make(env_id: str = "overcooked", **kwargs) -> JaxMARLOvercooked:
    """``jaxmarl.make``'s shape: ``make("overcooked", layout=..., ...)``. ``layout`` is a name (jaxcook's or
    JaxMARL's: ``coord_ring``, ...) or grid text, not a JaxMARL layout dict."""
    if env_id.lower() not in ("overcooked", "jaxcook_overcooked"):
        raise ValueError(f"jaxcook's JaxMARL face makes 'overcooked' only, got {env_id!r}")
    return JaxMARLOvercooked(**kwargs)
