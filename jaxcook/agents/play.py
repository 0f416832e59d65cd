"""Games between two policies (:mod:`jaxcook.agents.policy`), vmapped over games, for either seating.

``play`` is pure and jit-able and returns the batch of final states, so callers read the sparse return and
the per-player event counters (objects placed, onions potted, soups plated and delivered, ...) of every game.
Actions are sampled, as in the 2019 evaluations. ``play_games`` / ``cross_play`` are the network-vs-network
shorthands used for self-play populations.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.policy import NetworkPolicy, Policy, observe_step
from jaxcook.agents.seats import joint_action, observe_all, observers, seat_act
from jaxcook.env import EnvParams, Overcooked
from jaxcook.env.types import State


def play(params: EnvParams, policy_a: Policy, params_a, policy_b: Policy, params_b, key, num_games: int,
         seat_a: int, horizon: int = 400) -> State:
    """The final states of ``num_games`` games of ``horizon`` steps with A in seat ``seat_a``."""
    return play_with_stats(params, policy_a, params_a, policy_b, params_b, key, num_games, seat_a, horizon)[0]


def play_with_stats(params: EnvParams, policy_a: Policy, params_a, policy_b: Policy, params_b, key,
                    num_games: int, seat_a: int, horizon: int = 400, record=None):
    """Like :func:`play`, plus per-game cooperation measures and A's final memory:
    ``(final states, {"collisions", "idle_a", "blocked_a"}: int32 [games], carry_a)``.

    collisions: steps where both players' moves were cancelled by a collision; idle_a: steps A chose STAY;
    blocked_a: steps A chose a move and did not change position (a wall, a counter or the partner in the way;
    turning to face a counter counts). ``seat_a`` may be traced (vmap over seatings).

    ``record(state, joint_action, info, params) -> array`` (one game, jit-able), if given, is summed over the
    steps of every game and returned as ``stats["record"]`` (e.g. the style counters of
    :mod:`jaxcook.styles.features`).
    """
    n = num_games
    observe = observers(policy_a, policy_b)
    env = Overcooked()
    seat_a = jnp.asarray(seat_a, jnp.int32)
    seats_a = jnp.full((n,), seat_a, jnp.int32)
    seats_b = 1 - seats_a

    def body(carry, _):
        state, ca, cb, key, stats = carry
        key, ka, kb = jax.random.split(key, 3)
        obs = observe_all(observe, state, params)
        act_a, ca = seat_act(policy_a, params_a, obs, state, seats_a, ca, ka, params)
        act_b, cb = seat_act(policy_b, params_b, obs, state, seats_b, cb, kb, params)
        joint = joint_action(seat_a, act_a, act_b)
        ca, cb = observe_step(policy_a, ca, joint, seats_a), observe_step(policy_b, cb, joint, seats_b)
        new, info = jax.vmap(env.step_env, in_axes=(0, 0, None))(state, joint, params)
        moved = jnp.any(jnp.take(new.pos, seat_a, axis=1) != jnp.take(state.pos, seat_a, axis=1), axis=-1)
        is_move = act_a < 4
        stats = {**stats, "collisions": stats["collisions"] + info.collided.astype(jnp.int32),
                 "idle_a": stats["idle_a"] + (act_a == 4).astype(jnp.int32),
                 "blocked_a": stats["blocked_a"] + (is_move & ~moved).astype(jnp.int32)}
        if record is not None:
            stats["record"] = stats["record"] + jax.vmap(record, in_axes=(0, 0, 0, None))(state, joint, info, params)
        return (new, ca, cb, key, stats), None

    key, k0 = jax.random.split(key)
    _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k0, n), params)
    zeros = jnp.zeros((n,), jnp.int32)
    stats0 = {"collisions": zeros, "idle_a": zeros, "blocked_a": zeros}
    if record is not None:
        _, info0 = jax.eval_shape(lambda s: jax.vmap(env.step_env, in_axes=(0, 0, None))(
            s, jnp.zeros((n, 2), jnp.int32), params), state)
        shape = jax.eval_shape(jax.vmap(record, in_axes=(0, 0, 0, None)), state, jnp.zeros((n, 2), jnp.int32),
                               info0, params)
        stats0["record"] = jnp.zeros(shape.shape, shape.dtype)
    carry = (state, policy_a.init_carry(n), policy_b.init_carry(n), key, stats0)
    (state, ca, _, _, stats), _ = jax.lax.scan(body, carry, None, length=horizon)
    return state, stats, ca


def play_games(env: Overcooked, params: EnvParams, net_a, params_a, net_b, params_b, key, num_games: int,
               seat_a: int, obs_b: Overcooked | None = None, horizon: int = 400) -> jax.Array:
    """float32 [num_games]: sparse return of games between two networks reading ``env.obs`` (B: ``obs_b``)."""
    pa = NetworkPolicy(net_a, env.obs)
    pb = NetworkPolicy(net_b, (obs_b or env).obs)
    return play(params, pa, params_a, pb, params_b, key, num_games, seat_a, horizon).sparse_return


def play_both_seats(params: EnvParams, policy_a: Policy, params_a, policy_b: Policy, params_b, key,
                    num_games: int, horizon: int = 400) -> jax.Array:
    """float32 [2, num_games]: sparse returns with A in seat 0, then with A in seat 1 (the key split in two, one
    half per seating). One game loop vmapped over the seating: one scan to trace and compile, not two."""
    return jax.vmap(lambda seat, k: play(params, policy_a, params_a, policy_b, params_b, k, num_games, seat,
                                         horizon).sparse_return)(jnp.arange(2), jax.random.split(key))


# one compiled game loop per (policy pair, games, horizon) and parameter shapes: every caller with equal (static,
# hashable) policies reuses it, e.g. each BC model of one architecture evaluated after training
jit_play_both_seats = jax.jit(play_both_seats, static_argnames=("policy_a", "policy_b", "num_games", "horizon"))


def over_pairs(one, stacked_a, stacked_b, keys: jax.Array):
    """``one(params_a, params_b, seat_a, key)`` for every member of ``stacked_a`` with every member of
    ``stacked_b`` in both seatings: outputs with a leading ``[A, P, 2]``.

    ``keys`` is ``[A, P]`` keys, one per pair, split in two for the seatings as :func:`play_both_seats` splits
    it, so each pair gets exactly what it would get alone. The (agent, partner, seat) triples are one vmapped
    batch (the members' params gathered per triple), not three nested vmaps: the game loop is traced and
    batched once, which makes the program several times cheaper to build, and it runs as fast.
    ``stacked_a`` / ``stacked_b`` may be None (a policy without params: ``one`` gets None).
    """
    a, p = keys.shape[:2]
    ai, pi, si = (x.ravel() for x in np.meshgrid(np.arange(a), np.arange(p), np.arange(2), indexing="ij"))
    seat_keys = jax.vmap(jax.random.split)(keys.reshape(a * p, *keys.shape[2:]))
    seat_keys = seat_keys.reshape(a * p * 2, *keys.shape[2:])

    def take(tree, idx):
        return None if tree is None else jax.tree.map(lambda x: x[idx], tree)

    out = jax.vmap(one, in_axes=(None if stacked_a is None else 0, None if stacked_b is None else 0, 0, 0))(
        take(stacked_a, ai), take(stacked_b, pi), jnp.asarray(si, jnp.int32), seat_keys)
    return jax.tree.map(lambda x: x.reshape(a, p, 2, *x.shape[1:]), out)


def cross_play(env: Overcooked, params: EnvParams, net, agents, partners, key, num_games: int,
               horizon: int = 400) -> jax.Array:
    """float32 [A, P, 2, num_games]: every agent with every partner, agent in seat 0 and in seat 1.

    ``agents`` and ``partners`` are params stacked along a leading axis (populations of ``net``).
    """
    policy = NetworkPolicy(net, env.obs)
    a = jax.tree.leaves(agents)[0].shape[0]
    p = jax.tree.leaves(partners)[0].shape[0]
    keys = jax.random.split(key, a * p).reshape(a, p, -1)
    return over_pairs(lambda pa, pb, seat, k: play(params, policy, pa, policy, pb, k, num_games, seat,
                                                   horizon).sparse_return, agents, partners, keys)
