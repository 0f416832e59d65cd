"""Games between two policies, vmapped: the sparse return of every game, for any seating.

A policy here is ``(network, params)`` with ``network.apply(params, obs) -> (distribution, value)``;
actions are sampled (as in the 2019 evaluations). ``play_games`` is pure and jit-able; ``cross_play``
vmaps it over every (agent, partner) pair of two stacked populations of the same network.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxcook.env import EnvParams, Overcooked


def play_games(env: Overcooked, params: EnvParams, net_a, params_a, net_b, params_b, key, num_games: int,
               seat_a: int, obs_b: Overcooked | None = None, horizon: int = 400) -> jax.Array:
    """float32 [num_games]: sparse return of ``num_games`` games of ``horizon`` steps, A in seat ``seat_a``."""
    obs_b = obs_b or env
    n = num_games

    def body(carry, _):
        state, key = carry
        key, ka, kb = jax.random.split(key, 3)
        obs = jax.vmap(env.observe, in_axes=(0, None))(state, params)
        ob = obs if obs_b is env else jax.vmap(obs_b.observe, in_axes=(0, None))(state, params)
        act_a = net_a.apply(params_a, obs[:, seat_a])[0].sample(seed=ka)
        act_b = net_b.apply(params_b, ob[:, 1 - seat_a])[0].sample(seed=kb)
        joint = jnp.stack([act_a, act_b], -1) if seat_a == 0 else jnp.stack([act_b, act_a], -1)
        state, _ = jax.vmap(env.step_env, in_axes=(0, 0, None))(state, joint.astype(jnp.int32), params)
        return (state, key), None

    key, k0 = jax.random.split(key)
    _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k0, n), params)
    (state, _), _ = jax.lax.scan(body, (state, key), None, length=horizon)
    return state.sparse_return


def cross_play(env: Overcooked, params: EnvParams, net, agents, partners, key, num_games: int,
               horizon: int = 400) -> jax.Array:
    """float32 [A, P, 2, num_games]: every agent with every partner, agent in seat 0 and in seat 1.

    ``agents`` and ``partners`` are params stacked along a leading axis (populations of ``net``).
    """
    def one(pa, pb, k):
        k0, k1 = jax.random.split(k)
        return jnp.stack([play_games(env, params, net, pa, net, pb, k0, num_games, 0, horizon=horizon),
                          play_games(env, params, net, pa, net, pb, k1, num_games, 1, horizon=horizon)])

    a = jax.tree.leaves(agents)[0].shape[0]
    p = jax.tree.leaves(partners)[0].shape[0]
    keys = jax.random.split(key, a * p).reshape(a, p, -1)
    return jax.vmap(lambda pa, ks: jax.vmap(lambda pb, k: one(pa, pb, k))(partners, ks))(agents, keys)
