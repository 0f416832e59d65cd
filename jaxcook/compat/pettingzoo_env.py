"""A PettingZoo ``ParallelEnv`` face of jaxcook (``pip install jaxcook[pettingzoo]``): numpy in, numpy out.

Agents ``agent_0`` and ``agent_1`` (seat 0 and seat 1), each with ``Discrete(6)`` actions (N, S, E, W, STAY,
INTERACT, the reference's order) and its own observation (``obs``: any of jaxcook's, each player's view). Both get
the team's sparse reward each step; each player's own sparse and shaped reward are in its info. The game ends
only at the horizon: every agent is truncated there (never terminated) and ``agents`` empties, as PettingZoo asks.

    env = OvercookedParallelEnv("cramped_room", render_mode="rgb_array")
    obs, infos = env.reset(seed=0)
    obs, rewards, terminations, truncations, infos = env.step({"agent_0": 4, "agent_1": 5})

``reset(seed=s)`` makes the game reproducible (the random start cells with ``random_start=True``); ``render()``
draws with jaxcook's renderer. An action out of range, or a missing agent's, raises
:class:`~jaxcook.compat.core.FaceError` (a ``ValueError``) naming it.
"""

from __future__ import annotations

import functools

import numpy as np

try:
    from gymnasium import spaces
    from gymnasium.utils import seeding
    from pettingzoo import ParallelEnv
except ImportError as e:  # the face is an optional extra
    raise ImportError(f"jaxcook.compat.pettingzoo_env needs pettingzoo ({e}): pip install 'jaxcook[pettingzoo]'") \
        from None

from jaxcook.compat.core import AGENTS, FaceError, NumpyGame, key_from, obs_bounds
from jaxcook.env.types import NUM_ACTIONS


class OvercookedParallelEnv(ParallelEnv):
    """One jaxcook game as a PettingZoo ``ParallelEnv`` (see the module docstring)."""

    metadata = {"name": "jaxcook_overcooked_v0", "render_modes": ["rgb_array", "ansi"], "render_fps": 5,
                "is_parallelizable": True}

    def __init__(self, layout="cramped_room", rules: str = "2019", obs: str = "featurized96",
                 obs_dtype=np.float32, random_start: bool = False, render_mode: str | None = None,
                 **overrides):
        if render_mode not in (None, "rgb_array", "ansi"):
            raise FaceError(f"render_mode must be 'rgb_array', 'ansi' or None, got {render_mode!r}")
        self.game = NumpyGame(layout, rules, obs, obs_dtype, random_start, **overrides)
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        low, high = obs_bounds(obs)
        self._obs_space = spaces.Box(low=low, high=high, shape=self.game.obs_shape, dtype=self.game.obs_dtype)
        self._np_random, _ = seeding.np_random(None)

    @functools.cache  # noqa: B019  (PettingZoo's own pattern: one space object per agent)
    def observation_space(self, agent):
        self._check_agent(agent)
        return self._obs_space

    @functools.cache  # noqa: B019
    def action_space(self, agent):
        self._check_agent(agent)
        return spaces.Discrete(NUM_ACTIONS)

    def _check_agent(self, agent):
        if agent not in AGENTS:
            raise FaceError(f"unknown agent {agent!r}; the agents are {list(AGENTS)}")

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        obs = self.game.reset(key_from(self._np_random))
        self.agents = list(AGENTS)
        return {a: obs[i] for i, a in enumerate(AGENTS)}, {a: {"seat": i, "timestep": 0} for i, a in enumerate(AGENTS)}

    def step(self, actions: dict):
        if not self.agents:
            raise FaceError("the game is over (or not started): call reset()")
        missing = [a for a in AGENTS if a not in actions]
        extra = [a for a in actions if a not in AGENTS]
        if missing or extra:
            raise FaceError(f"step() takes one action per agent {list(AGENTS)}; "
                            + (f"missing {missing}" if missing else f"unknown {extra}"))
        joint = []
        for a in AGENTS:
            v = np.asarray(actions[a])
            if v.shape != () or v.dtype.kind not in "iu" or not 0 <= int(v) < NUM_ACTIONS:
                raise FaceError(f"{a}: action out of range: {actions[a]!r}; actions are integers 0..{NUM_ACTIONS - 1} "
                                "(N, S, E, W, STAY, INTERACT)")
            joint.append(int(v))
        obs, reward, truncated, info = self.game.step(np.asarray(joint))
        observations = {a: obs[i] for i, a in enumerate(AGENTS)}
        rewards = {a: reward for a in AGENTS}
        terminations = {a: False for a in AGENTS}
        truncations = {a: truncated for a in AGENTS}
        infos = {a: {"seat": i, "timestep": info["timestep"], "sparse_reward": float(info["sparse_by_player"][i]),
                     "shaped_reward": float(info["shaped_by_player"][i])} for i, a in enumerate(AGENTS)}
        if truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode is None:
            return None
        return self.game.render(self.render_mode)

    def state(self) -> np.ndarray:
        """The global state: both players' observations stacked (``[2, ...]``)."""
        return np.asarray(self.game.env.observe(self.game.state, self.game.params), self.game.obs_dtype)

    def close(self):
        pass
