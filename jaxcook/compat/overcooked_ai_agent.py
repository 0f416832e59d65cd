"""jaxcook agents inside overcooked_ai: :class:`JaxcookAgent` is an overcooked_ai ``Agent`` whose
``action(state)`` takes the reference engine's ``OvercookedState`` and answers with a jaxcook policy's action and
its action probabilities, so a jaxcook agent (a trained PPO network, a BC model, the scripted cook, a zoo agent)
takes a seat in overcooked_ai's ``AgentPair`` / ``AgentEvaluator`` or drives an ``OvercookedEnv`` beside any of
its agents.

    agent = JaxcookAgent(policy, params, layout="cramped_room")       # e.g. from jaxcook.zoo.load(...)
    agent.set_agent_index(0)
    action, info = agent.action(state)                                 # Action.NORTH..., {"action_probs": [6]}

The state goes through :func:`jaxcook.env.interop.state_from_dict` (``state.to_dict()``: either engine's dict
format), the policy reads the observation it was trained on, computed by jaxcook; actions are sampled (as the 2019
evaluations do) with a jax key split per call, seeded by ``seed``. ``action_probs`` is the network's distribution
(a BC model's after its "unstuck" rule); a policy without one (scripted, random, the AA agent) reports the one-hot
of the action it chose. A policy with memory (BC's unstuck history, the AA agent) keeps it between calls;
``reset()`` clears it (overcooked_ai calls it between games).

The base class is overcooked_ai's own ``overcooked_ai_py.agents.agent.Agent`` when that package is installed; the
maintained reference fork this project tests against (``overcooked==0.2.1``) has no agents module, and there the
adapter keeps the same interface on its own (``action``, ``actions``, ``set_agent_index``, ``set_mdp``,
``reset``), which is all ``AgentPair`` and ``OvercookedEnv`` call.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.policy import BCPolicy, NetworkPolicy
from jaxcook.env import EnvParams, Overcooked, make_params
from jaxcook.env.interop import state_from_dict
from jaxcook.env.types import NUM_ACTIONS

try:  # the original overcooked_ai
    from overcooked_ai_py.agents.agent import Agent as _Base
    from overcooked_ai_py.mdp.actions import Action as _Action
except ImportError:
    try:  # the maintained fork (overcooked==0.2.1): no agents module
        from overcooked.mdp.actions import Action as _Action
    except ImportError:
        _Action = None

    class _Base:
        """overcooked_ai's ``Agent`` interface (``overcooked_ai_py.agents.agent.Agent``), for when it is absent."""

        def __init__(self):
            self.reset()

        def action(self, state):
            raise NotImplementedError

        def actions(self, states, agent_indices):
            return [self.action(s) for s in states]

        def set_agent_index(self, agent_index):
            self.agent_index = agent_index

        def set_mdp(self, mdp):
            self.mdp = mdp

        def reset(self):
            self.agent_index = None
            self.mdp = None


def _index_to_action():
    if _Action is None:
        raise ImportError("JaxcookAgent needs overcooked_ai (overcooked_ai_py) or its fork (pip install overcooked)")
    return _Action.INDEX_TO_ACTION


class JaxcookAgent(_Base):
    """A jaxcook policy (:mod:`jaxcook.agents.policy`) as an overcooked_ai agent (see the module docstring).

    ``layout`` (a name or grid text, with ``rules`` and further :func:`~jaxcook.env.make_params` fields) or
    ``env_params``: the game the policy reads; it must be the layout of the states it is given.
    """

    def __init__(self, policy: Any, params: Any, layout="cramped_room", rules: str = "2019",
                 env_params: EnvParams | None = None, seed: int = 0, agent_index: int | None = None, **overrides):
        self.policy, self.params = policy, params
        self.env_params = env_params if env_params is not None else make_params(layout, rules, **overrides)
        self.seed = seed
        self._actions = _index_to_action()
        self._decide = jax.jit(self._decide_fn)
        super().__init__()
        if agent_index is not None:
            self.set_agent_index(agent_index)

    def reset(self):
        super().reset()
        self._key = jax.random.PRNGKey(self.seed)
        self._carry = self.policy.init_carry(1)

    def _decide_fn(self, params, state, seat, carry, key):
        p = self.policy
        batch = jax.tree.map(lambda x: x[None], state)
        seats = jnp.full((1,), seat, jnp.int32)
        obs = None
        if p.obs is not None:
            obs = jnp.take(Overcooked(obs=p.obs).observe(state, self.env_params), seat, axis=0)[None]
        action, carry2 = p.act(params, obs, batch, seats, carry, key, self.env_params)
        if isinstance(p, BCPolicy):
            probs = p.probs(params, obs, batch, seats, carry)[0]
        elif isinstance(p, NetworkPolicy):
            probs = p.network.apply(params, obs)[0].probs[0]
        else:
            probs = jax.nn.one_hot(action[0], NUM_ACTIONS)
        return action[0], probs, carry2

    def action(self, state) -> tuple[Any, dict]:
        """(the reference engine's action, ``{"action_probs": float [6]}``) for ``state`` (an
        ``OvercookedState``, or its ``to_dict()``)."""
        if self.agent_index not in (0, 1):
            raise ValueError(f"set_agent_index(0 or 1) before action(); the agent index is {self.agent_index!r}")
        d = state if isinstance(state, dict) else state.to_dict()
        jstate = state_from_dict(d, self.env_params)
        self._key, k = jax.random.split(self._key)
        action, probs, self._carry = self._decide(self.params, jstate, self.agent_index, self._carry, k)
        return self._actions[int(action)], {"action_probs": np.asarray(probs, np.float64)}

    def actions(self, states, agent_indices):
        out = []
        for s, i in zip(states, agent_indices):
            self.set_agent_index(i)
            out.append(self.action(s))
        return out
