"""The policy interface: anything that can take a seat in a game (learner, frozen partner, scripted cook,
behaviour-cloned human model, later a person in a browser).

A policy is a static, hashable description (its network, the observation it reads, its options); its data
half is ``params`` (any pytree: a population is the same policy with params stacked on a leading axis); its
per-game memory is a ``carry`` (a pytree with a leading batch axis; ``()`` when there is none). Everything is
batched over ``B`` games:

    carry = policy.init_carry(B)
    action, carry = policy.act(params, obs, state, seat, carry, key, env_params)
    carry = observe_step(policy, carry, joint, seat)   # after the step: the joint action applied [B, 2]
    carry = policy.reset(carry, done)          # at episode boundaries: fresh memory where done

``obs`` is the ``[B, ...]`` observation named by ``policy.obs`` for the policy's own seat (``None`` when
``policy.obs`` is None: the policy reads the state), ``state`` the batched env :class:`State`, ``seat`` int32
``[B]`` the seat it plays. Actions are int32 ``[B]``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import jax
import jax.numpy as jnp
from flax import struct

from jaxcook.agents.scripted import greedy_action
from jaxcook.env.env import Overcooked
from jaxcook.env.types import NUM_ACTIONS, Action, EnvParams, State


class Policy(Protocol):
    obs: str | None

    def init_carry(self, batch: int) -> Any: ...

    def act(self, params, obs, state: State, seat: jax.Array, carry, key: jax.Array, env_params: EnvParams): ...

    def reset(self, carry, done: jax.Array): ...


def observe_step(policy, carry, joint: jax.Array, seat: jax.Array):
    """The policy's carry after a step whose joint action (int32 ``[B, 2]``, by seat) was ``joint``: a policy
    that remembers what its partner did has an ``observe(carry, joint, seat) -> carry`` method (the AA agent
    counts its partner's STAY actions); the others keep their carry. Every game loop calls this after the step."""
    fn = getattr(policy, "observe", None)
    return carry if fn is None else fn(carry, joint, seat)


def _reset_where(init, carry, done):
    return jax.tree.map(lambda i, c: jnp.where(done.reshape(done.shape + (1,) * (c.ndim - 1)), i, c), init, carry)


@dataclasses.dataclass(frozen=True)
class NetworkPolicy:
    """A network ``apply(params, obs) -> (distribution, value)`` sampled each step; no memory."""

    network: Any
    obs: str

    def init_carry(self, batch: int):
        return ()

    def act(self, params, obs, state, seat, carry, key, env_params):
        dist, _ = self.network.apply(params, obs)
        return dist.sample(seed=key).astype(jnp.int32), carry

    def reset(self, carry, done):
        return carry


@dataclasses.dataclass(frozen=True)
class RandomPolicy:
    """Uniformly random actions (``params`` unused: pass ``()``)."""

    obs: None = None

    def init_carry(self, batch: int):
        return ()

    def act(self, params, obs, state, seat, carry, key, env_params):
        b = seat.shape[0]
        return jax.random.randint(key, (b,), 0, NUM_ACTIONS, dtype=jnp.int32), carry

    def reset(self, carry, done):
        return carry


@dataclasses.dataclass(frozen=True)
class ScriptedPolicy:
    """The greedy scripted cook (:mod:`jaxcook.agents.scripted`), random w.p. ``epsilon`` (``params`` unused)."""

    epsilon: float = 0.1
    obs: None = None

    def init_carry(self, batch: int):
        return ()

    def act(self, params, obs, state, seat, carry, key, env_params):
        def one(st, s, k):
            greedy = jnp.where(s == 0, greedy_action(st, 0, env_params), greedy_action(st, 1, env_params))
            k1, k2 = jax.random.split(k)
            rand = jax.random.randint(k1, (), 0, NUM_ACTIONS, dtype=jnp.int32)
            return jnp.where(jax.random.uniform(k2) < self.epsilon, rand, greedy).astype(jnp.int32)

        return jax.vmap(one)(state, seat, jax.random.split(key, seat.shape[0])), carry

    def reset(self, carry, done):
        return carry


# ------------------------------------------------------------------------------------ the BC "unstuck" rule

@struct.dataclass
class StuckHistory:
    """The last ``k`` (position, orientation, action) of the policy's player, per game."""

    pos: jax.Array  # int32 [B, k, 2]
    dir: jax.Array  # int32 [B, k]
    action: jax.Array  # int32 [B, k]
    count: jax.Array  # int32 [B]: actions recorded this episode, capped at k + 1


def init_history(batch: int, stuck_time: int) -> StuckHistory:
    k = stuck_time
    return StuckHistory(pos=jnp.zeros((batch, k, 2), jnp.int32), dir=jnp.zeros((batch, k), jnp.int32),
                        action=jnp.zeros((batch, k), jnp.int32), count=jnp.zeros((batch,), jnp.int32))


def unstuck_probs(probs: jax.Array, hist: StuckHistory, pos: jax.Array, direction: jax.Array) -> jax.Array:
    """The reference BC agent's rule (``ImitationAgentFromPolicy.unblock_if_stuck``, ``stuck_time = k``):
    once ``k + 1`` actions are recorded this episode, if the player's position and orientation were the same
    at the last ``k`` decisions and now, the actions taken at those ``k`` decisions get probability 0 and the
    rest are renormalised. ``probs`` [B, A]; ``pos`` [B, 2]; ``direction`` [B]."""
    k = hist.dir.shape[1]
    same = jnp.all(hist.pos == pos[:, None, :], axis=(1, 2)) & jnp.all(hist.dir == direction[:, None], axis=1)
    stuck = (hist.count >= k + 1) & same
    taken = jnp.any(jax.nn.one_hot(hist.action, probs.shape[-1], dtype=jnp.bool_), axis=1)  # [B, A]
    masked = jnp.where(stuck[:, None] & taken, 0.0, probs)
    total = masked.sum(-1, keepdims=True)
    # all mass on the removed actions (the reference would divide by zero): uniform over the others
    fallback = jnp.where(taken, 0.0, 1.0)
    fallback = fallback / fallback.sum(-1, keepdims=True)
    return jnp.where(total > 1e-12, masked / jnp.maximum(total, 1e-12), fallback)


def push_history(hist: StuckHistory, pos: jax.Array, direction: jax.Array, action: jax.Array) -> StuckHistory:
    k = hist.dir.shape[1]
    return StuckHistory(
        pos=jnp.concatenate([hist.pos[:, 1:], pos[:, None]], axis=1),
        dir=jnp.concatenate([hist.dir[:, 1:], direction[:, None]], axis=1),
        action=jnp.concatenate([hist.action[:, 1:], action[:, None]], axis=1),
        count=jnp.minimum(hist.count + 1, k + 1),
    )


@dataclasses.dataclass(frozen=True)
class BCPolicy:
    """A behaviour-cloned policy as the reference's BC agent plays it: actions sampled from the network's
    probabilities (``stochastic``; else argmax), with STAY removed if ``no_waits`` and the "unstuck" rule if
    ``stuck_time > 0`` (the reference default: 3)."""

    network: Any
    obs: str = "featurized62"
    stuck_time: int = 3
    no_waits: bool = False
    stochastic: bool = True

    def init_carry(self, batch: int):
        return init_history(batch, self.stuck_time) if self.stuck_time > 0 else ()

    def probs(self, params, obs, state, seat, carry):
        dist, _ = self.network.apply(params, obs)
        probs = dist.probs
        if self.no_waits:
            probs = probs.at[:, Action.STAY].set(0.0)
            probs = probs / probs.sum(-1, keepdims=True)
        if self.stuck_time > 0:
            pos, direction = _seat_pos_dir(state, seat)
            probs = unstuck_probs(probs, carry, pos, direction)
        return probs

    def act(self, params, obs, state, seat, carry, key, env_params):
        probs = self.probs(params, obs, state, seat, carry)
        if self.stochastic:
            action = jax.random.categorical(key, jnp.log(jnp.maximum(probs, 1e-30)), axis=-1)
        else:
            action = jnp.argmax(probs, axis=-1)
        action = action.astype(jnp.int32)
        if self.stuck_time > 0:
            pos, direction = _seat_pos_dir(state, seat)
            carry = push_history(carry, pos, direction, action)
        return action, carry

    def reset(self, carry, done):
        if self.stuck_time == 0:
            return carry
        return _reset_where(init_history(done.shape[0], self.stuck_time), carry, done)


@struct.dataclass
class PoolParams:
    """One slot of a :class:`PoolPolicy` population: every member policy's params and which one plays."""

    members: tuple  # params of each of the pool's policies (the slot's own at ``which``, a filler elsewhere)
    which: jax.Array  # int32 []: the policy this slot plays (a leading slot axis when stacked)


@dataclasses.dataclass(frozen=True)
class PoolPolicy:
    """A partner population of several policies (e.g. self-play checkpoints and BC models, each reading its own
    observation) as one policy: params are :class:`PoolParams` stacked over slots, and a slot plays
    ``policies[which]``. Every member policy acts each step and the slot's is kept (a select, as ``vmap``
    needs); their observations are computed from the state. Build the stacked slots with :func:`pool_slots`."""

    policies: tuple
    obs: None = None

    def init_carry(self, batch: int):
        return tuple(p.init_carry(batch) for p in self.policies)

    def act(self, params: PoolParams, obs, state, seat, carry, key, env_params):
        actions, carries = [], []
        for i, (policy, k) in enumerate(zip(self.policies, jax.random.split(key, len(self.policies)))):
            own = None
            if policy.obs is not None:
                both = jax.vmap(Overcooked(obs=policy.obs).observe, in_axes=(0, None))(state, env_params)
                own = jnp.take_along_axis(both, seat.reshape((-1, 1) + (1,) * (both.ndim - 2)), axis=1)[:, 0]
            a, c = policy.act(params.members[i], own, state, seat, carry[i], k, env_params)
            actions.append(a)
            carries.append(c)
        return jnp.stack(actions)[params.which], tuple(carries)

    def observe(self, carry, joint, seat):
        return tuple(observe_step(p, c, joint, seat) for p, c in zip(self.policies, carry))

    def reset(self, carry, done):
        return tuple(p.reset(c, done) for p, c in zip(self.policies, carry))


def pool_slots(members: list, slots: list[tuple[int, int]]) -> PoolParams:
    """PoolParams stacked over ``slots``: ``members[i]`` holds policy i's params stacked over its models, and slot
    ``(i, j)`` plays model ``j`` of policy ``i`` (the other policies' entries hold their model 0, unused)."""
    for i, j in slots:
        if not 0 <= i < len(members):
            raise ValueError(f"slot ({i}, {j}) names policy {i} of {len(members)}")
        n = jax.tree.leaves(members[i])[0].shape[0] if jax.tree.leaves(members[i]) else 1
        if not 0 <= j < n:
            raise ValueError(f"slot ({i}, {j}) names model {j} of policy {i}'s {n}")
    pick = [[j if i == which else 0 for which, j in slots] for i in range(len(members))]
    stacked = tuple(jax.tree.map(lambda x, idx=idx: jnp.asarray(x)[jnp.asarray(idx)], m)
                    for m, idx in zip(members, pick))
    return PoolParams(members=stacked, which=jnp.asarray([i for i, _ in slots], jnp.int32))


def _seat_pos_dir(state: State, seat: jax.Array) -> tuple[jax.Array, jax.Array]:
    pos = jnp.take_along_axis(state.pos, seat[:, None, None], axis=1)[:, 0]  # [B, 2]
    direction = jnp.take_along_axis(state.dir, seat[:, None], axis=1)[:, 0]
    return pos, direction
