"""The AA agent's alignment at server batch sizes: the same weights and actions as before it was made fast.

Until 2026-12-24 :func:`jaxcook.solvers.simplex.project` was written as 4 K scalar-row expressions stacked on a
last axis; XLA fused them into one loop that took 77-100 ms for 1,024 points on 2 cores (the AA partner's
jitted tick 10x the PPO one). The slab formulation is ~100x faster. These tests keep the old formulation as the
reference: the weights must match it bit for bit, and the AA partner's actions and model use in the play
server's batched tick must be those of the old path for hundreds of ticks.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcook.archetypes.agent as agent_module
from jaxcook.agents.networks import make_network
from jaxcook.archetypes.agent import AAAgent, AAParams
from jaxcook.env.types import Action
from jaxcook.solvers.simplex import project, simplex_projector
from jaxcook.web.games import Arena, TickEngine, make_tick
from jaxcook.web.partners import Partner

# feature units (onions, dishes, soups, ... per game) as train/coop.py fits them
ARCHETYPES = np.array([[6.0, 2.0, 1.0, 3.0], [1.0, 6.0, 4.0, 1.0], [3.0, 1.0, 6.0, 2.0], [2.0, 3.0, 2.0, 6.0]])


def project_before(proj, x):
    """The projection as written until 2026-12-24 (the reference for bit-for-bit equality)."""
    k = proj.archetypes.shape[0]
    nf = proj.const.shape[0] // (2 * k)
    batch = x.shape[:-1]
    xt = x.reshape(-1, x.shape[-1]).T
    out = proj.lin.T @ xt + proj.const[:, None]
    scores = [functools.reduce(jnp.minimum, [out[nf * k + f * k + j] for j in range(k)]) for f in range(nf)]
    best = functools.reduce(jnp.maximum, scores)
    picks = [(sc >= best).astype(out.dtype) for sc in scores]
    w = [jnp.maximum(sum(picks[f] * out[f * k + j] for f in range(nf)), 0.0) for j in range(k)]
    total = jnp.maximum(sum(w), jnp.finfo(out.dtype).tiny)
    return jnp.stack([v / total for v in w], axis=-1).reshape(batch + (k,))


def _points(n, vertices, seed):
    """n points inside, outside and on the hull: random ones at several scales, then the vertices and zeros."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 12, (n, vertices.shape[1])) * rng.choice([0.02, 0.3, 1.0, 3.0], (n, 1))
    special = np.concatenate([vertices, np.zeros((8, vertices.shape[1]))])[:n]
    x[: len(special)] = special
    return x


@pytest.mark.parametrize("k", [2, 3, 4])
def test_the_projection_gives_the_old_formulations_weights_bit_for_bit(k):
    rng = np.random.default_rng(k)
    arche = np.concatenate([ARCHETYPES, rng.uniform(0, 8, (1, 4))])[:k]
    proj = simplex_projector(arche, dtype=np.float32)
    for n in (1, 7, 512, 1024):
        x = jnp.asarray(_points(n, arche, n + k), jnp.float32)
        new = np.asarray(jax.jit(project)(proj, x))
        old = np.asarray(jax.jit(project_before)(proj, x))
        np.testing.assert_array_equal(new, old, err_msg=f"k={k} n={n}")
        np.testing.assert_allclose(new.sum(-1), 1.0, atol=1e-5)
    # batch axes of any shape, as a vmapped policy gives them
    x = jnp.asarray(_points(60, arche, 0).reshape(3, 20, 4), jnp.float32)
    np.testing.assert_array_equal(np.asarray(project(proj, x)), np.asarray(project_before(proj, x)))


def _aa_partner(rule="mix"):
    net = make_network("mlp", hidden=(32, 32))
    models = [net.init(jax.random.PRNGKey(k), jnp.zeros((1, 96), jnp.float32)) for k in range(4)]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *models)
    agent = AAAgent(network=net, obs="featurized96", num_models=4, rule=rule)
    params = AAParams(models=stacked, projector=simplex_projector(ARCHETYPES, dtype=np.float32))
    return Partner("aa", "aa", agent, params, "cramped_room")


def _play(engine, fn, ticks, capacity, seed):
    """``ticks`` ticks of a full batch of AA games (the person in seat 0 presses random keys and, every 10
    ticks, gets random event tallies, so the alignments spread over the simplex; games end and new ones take
    their slots): the joint actions and the AA carries of every tick."""
    arena = Arena(engine, capacity)
    for slot in range(capacity):
        arena.add(slot, "cramped_room", "2019", 20, 400, "aa", 1)
    rng = np.random.default_rng(seed)
    joints, weights, usage = [], [], []
    for t in range(ticks):
        keys = rng.integers(0, 6, capacity)
        arena.keys[:, 0] = keys
        if t % 50 == 49:  # a few games end and new ones start in their slots (fresh carries)
            for slot in rng.choice(capacity, 5, replace=False):
                arena.remove(int(slot))
                arena.add(("new", t, slot), "cramped_room", "2019", 20, 400, "aa", 1)
        if t % 10 == 5:  # people of every style: the person's event counters set to random tallies
            ec = arena.state.event_counts
            ec[:, 0] = rng.integers(0, 8, ec[:, 0].shape) * rng.integers(0, 2, ec[:, 0].shape)
        state, k, pid, seat, fresh, active, counter = arena.snapshot()[0]
        nxt, joint, _, _, arena.carries = fn(state, k, pid, seat, arena.params, engine.partner_params,
                                             arena.carries, fresh, active, counter, engine.base_key)
        arena.state = jax.tree.map(np.array, nxt)
        joints.append(np.asarray(joint))
        weights.append(np.asarray(arena.carries[0].weights))
        usage.append(np.asarray(arena.carries[0].usage))
    return np.stack(joints), np.stack(weights), np.stack(usage), arena


def test_the_aa_partners_actions_in_the_server_tick_are_those_of_the_old_path(monkeypatch):
    """The default rule (mix, weights to the 4th power): the weights, the model use and the actions."""
    partner = _aa_partner()
    capacity, ticks = 128, 300
    engine = TickEngine([partner], ["cramped_room"], buckets=(capacity,))
    fast = jax.jit(make_tick((partner.policy,), (False,)))
    joint_new, w_new, u_new, arena = _play(engine, fast, ticks, capacity, seed=1)
    monkeypatch.setattr(agent_module, "project", project_before)
    old = jax.jit(make_tick((partner.policy,), (False,)))  # traced afresh: AAAgent.alignment calls the old one
    joint_old, w_old, u_old, _ = _play(engine, old, ticks, capacity, seed=1)
    np.testing.assert_array_equal(joint_new, joint_old)
    np.testing.assert_array_equal(u_new, u_old)
    # the projection's weights are the same bit for bit (above); the agent's sharpening after it (w ** 4,
    # renormalised) is compiled by XLA into whichever loop the producer leaves, and its vectorised and scalar
    # pow can differ in the last bit (seen at 1,024 games with XLA's default flags: 0.1% of the entries, 1 ulp;
    # no action changed over 200 ticks)
    np.testing.assert_array_max_ulp(w_new, w_old, maxulp=2)
    # the comparison means something: the partners moved, their weights changed with their features, and
    # their actions are not all STAY
    assert (joint_new[:, :, 1] != Action.STAY).mean() > 0.5
    assert len(np.unique(w_new.reshape(-1, 4).round(3), axis=0)) > 50
    assert len(np.unique(w_new[-1].argmax(1))) >= 2  # games lean on different models
    assert int(np.asarray(arena.state.time).max()) == ticks


SPEED_CHILD = """
import time, jax, jax.numpy as jnp, numpy as np
from jaxcook.solvers.simplex import project, simplex_projector
proj = simplex_projector(np.array(%r), dtype=np.float32)
x = jnp.asarray(np.random.default_rng(0).uniform(0, 12, (1024, 4)), jnp.float32)
f = jax.jit(lambda x: project(proj, x) ** 4.0 / 2.0)  # a consumer fused after it, as the agent's sharpening
jax.block_until_ready(f(x))
best = np.inf
for _ in range(15):
    t0 = time.perf_counter()
    jax.block_until_ready(f(x))
    best = min(best, time.perf_counter() - t0)
print(best)
"""


def test_projecting_a_server_batch_takes_milliseconds_not_tens_of_them():
    """1,024 points took 77-100 ms before (jitted, 2 CPU cores) and take about 1 ms now. Timed in a child
    with XLA's default flags: the tests' own (conftest) compile with other emitters, under which the old
    formulation was fast too. The bound leaves 10x for a loaded machine."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", SPEED_CHILD % ARCHETYPES.tolist()], env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    best = float(out.stdout.split()[-1])
    assert best < 0.012, f"{best * 1e3:.1f} ms for 1,024 points"
