"""One seat's move, written once: observe -> the seat's view -> the policy's act -> the joint action (then each
policy's memory sees it: :func:`jaxcook.agents.policy.observe_step`). The game loops
of evaluation (:mod:`jaxcook.agents.play`), training's partner seat (:mod:`jaxcook.rl.ppo`) and the play server's
tick (:mod:`jaxcook.web.games`) all take their seats through these functions.

Shapes: a batch of ``B`` games; observations of both players ``[B, 2, ...]``; ``seat`` int32 ``[B]`` (or a scalar,
the same seat in every game).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxcook.agents.policy import Policy
from jaxcook.env import Overcooked


def observers(*policies: Policy) -> dict:
    """``obs name -> observe(state, params)`` for the observations these policies read (each computed once)."""
    return {p.obs: Overcooked(obs=p.obs).observe for p in policies if p.obs is not None}


def observe_all(observe: dict, state, env_params, params_axis: int | None = None) -> dict:
    """Both players' observations of a batch of states, per observation name: ``{name: [B, 2, ...]}``
    (``params_axis``: 0 where ``env_params`` are batched with the states, None where shared)."""
    return {name: jax.vmap(fn, in_axes=(0, params_axis))(state, env_params) for name, fn in observe.items()}


def seat_view(obs: jax.Array, seat: jax.Array) -> jax.Array:
    """``obs[b, seat[b]]``: the seat's own observation ``[B, ...]`` from both players' ``[B, 2, ...]`` (a select of
    the two, not a gather: cheaper in the server's tick, and exact)."""
    seat = jnp.broadcast_to(jnp.asarray(seat, jnp.int32), obs.shape[:1])
    s = seat.reshape(seat.shape + (1,) * (obs.ndim - 2))
    return jnp.where(s == 0, obs[:, 0], obs[:, 1])


def seat_act(policy: Policy, params, obs: dict, state, seat: jax.Array, carry, key: jax.Array, env_params):
    """The policy's ``(action [B], carry)`` in ``seat``, reading its own observation from ``obs`` (as
    :func:`observe_all` returns them; a policy without one, e.g. scripted, reads the state)."""
    o = None if policy.obs is None else seat_view(obs[policy.obs], seat)
    return policy.act(params, o, state, seat, carry, key, env_params)


def joint_action(seat_a: jax.Array, act_a: jax.Array, act_b: jax.Array) -> jax.Array:
    """int32 ``[B, 2]``: A's action in seat ``seat_a``, B's in the other."""
    seat_a = jnp.asarray(seat_a)
    seat_a = seat_a[..., None] if seat_a.ndim else seat_a
    return jnp.where(seat_a == 0, jnp.stack([act_a, act_b], -1), jnp.stack([act_b, act_a], -1)).astype(jnp.int32)
