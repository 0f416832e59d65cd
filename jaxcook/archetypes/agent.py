"""The archetypal-analysis (AA) agent: an ensemble of cooperative models, one per archetype, chosen online by
the partner's alignment to the archetypes.

Each step the agent reads its partner's per-episode event counters (the simulator's event log,
:attr:`State.event_counts`), turns them into the study's features (:mod:`jaxcook.archetypes.playdata`), scales
them by elapsed time to a full game (``features * horizon / t``), and computes the partner's convex weights
against the archetypes exactly (:mod:`jaxcook.solvers.simplex`). Archetypes with a fifth column also place the
partner by how often it stood still: the count of its STAY actions (:data:`STAYS`), which the agent keeps from
the joint actions the game loop shows it after each step (:meth:`AAAgent.observe`). The four event features
cannot tell a person (or a BC model of people) from a self-play partner that does half the work; the STAY count
can (BC models of the 2019 players stand still about half the game, self-play partners 1-20%; docs/aa_study.md).
Then, by ``rule``:

* ``"sample"`` (the paper's rule): act with the cooperative model drawn with those weights, afresh each step;
* ``"mix"`` (the default, :data:`DEFAULT_RULE`): sample from the weighted mixture of the models' action
  distributions;
* ``"ema"``: as ``"sample"``, with the weights smoothed by an exponential moving average (``smoothing``);
* ``"hysteresis"``: keep the current model until another's weight beats it by ``margin``, then switch to the
  heaviest (cures the study's "indecision" between near-even mixtures).

All cooperative models share one network (params stacked on a leading axis of size K). The carry holds the
smoothed weights, the current model, and counts of model switches (for the study's indecision measure).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxcook.archetypes.playdata import FEATURE_MATRIX
from jaxcook.env.types import Action
from jaxcook.solvers.simplex import SimplexProjector, project

RULES = ("sample", "mix", "ema", "hysteresis")
#: the alignment's optional fifth feature: the partner's STAY actions so far (archetypes of 5 columns)
STAYS = "stays"
#: the rule the AA agent plays by unless told otherwise: ``"mix"`` with the weights to the 4th power scored best with
#: unseen and human-proxy partners of the rules measured, without the paper's per-step model draws' indecision
#: (docs/aa_study.md)
DEFAULT_RULE = "mix"
#: each rule's default sharpening of the weights (:attr:`AAAgent.sharpen`)
RULE_SHARPEN = {"mix": 4.0}


@struct.dataclass
class AAParams:
    models: Any  # cooperative models' params, stacked [K, ...]
    projector: SimplexProjector  # the archetypes (feature units) and their per-face solutions


@struct.dataclass
class AACarry:
    weights: jax.Array  # float32 [B, K]: the (smoothed) alignment used this step
    current: jax.Array  # int32 [B]: the model that acted last
    switches: jax.Array  # int32 [B]: times the acting model changed this episode
    features: jax.Array  # float32 [B, 4]: the partner's features so far (unscaled)
    settled_at: jax.Array  # int32 [B]: the last step at which the heaviest archetype changed
    usage: jax.Array  # int32 [B, K]: steps each model acted this episode (the heaviest, for "mix")
    stays: jax.Array  # int32 [B]: the partner's STAY actions this episode (from :meth:`AAAgent.observe`)


def partner_features(state, seat: jax.Array) -> jax.Array:
    """float32 [B, 4]: the study features of the player in the other seat, from the episode's event counters."""
    ec = state.event_counts  # [B, 2, E]
    counts = jnp.where((seat == 0)[:, None], ec[:, 1], ec[:, 0])  # [B, E] (a select, not a gather)
    cols = [np.nonzero(FEATURE_MATRIX[:, j])[0] for j in range(FEATURE_MATRIX.shape[1])]  # static event columns
    return jnp.stack([sum(counts[:, int(e)] for e in c) for c in cols], axis=-1).astype(jnp.float32)


@dataclasses.dataclass(frozen=True)
class AAAgent:
    network: Any
    obs: str
    num_models: int
    rule: str = DEFAULT_RULE
    smoothing: float = 0.05  # "ema": weight of the newest alignment
    margin: float = 0.2  # "hysteresis": how much heavier another model must be to take over
    horizon: int = 400
    # the alignment's weights raised to this power and renormalised before the rule uses them (> 1 leans on the
    # heaviest archetype's model: weights 0.58 / 0.23 / 0.15 / 0.04 become 0.97 / 0.02 / 0.00 / 0.00 at 4); None:
    # the rule's own (:data:`RULE_SHARPEN`: 4 for "mix", as measured in docs/aa_study.md; 1, the raw weights, else)
    sharpen: float | None = None
    # lean on the generalist model (index ``generalist``; -1: the last, the human model of train/coop.py) while the
    # partner's weights are young: the weights used at step t are c w + (1 - c) e_generalist with c = t / (t +
    # trust); 0 = off
    trust: int = 0
    generalist: int = -1

    def __post_init__(self):
        if self.rule not in RULES:
            raise ValueError(f"unknown AA rule {self.rule!r}; choose from {RULES}")
        if self.sharpen is not None and not self.sharpen > 0:
            raise ValueError(f"sharpen must be > 0, got {self.sharpen}")
        if self.trust < 0 or not -self.num_models <= self.generalist < self.num_models:
            raise ValueError(f"trust must be >= 0 and generalist one of the {self.num_models} models, got "
                             f"{self.trust}, {self.generalist}")

    @property
    def power(self) -> float:
        """The sharpening in force (``sharpen``, or the rule's own)."""
        return float(self.sharpen) if self.sharpen is not None else RULE_SHARPEN.get(self.rule, 1.0)

    def init_carry(self, batch: int) -> AACarry:
        k = self.num_models
        return AACarry(weights=jnp.full((batch, k), 1.0 / k, jnp.float32), current=jnp.zeros((batch,), jnp.int32),
                       switches=jnp.zeros((batch,), jnp.int32), features=jnp.zeros((batch, 4), jnp.float32),
                       settled_at=jnp.zeros((batch,), jnp.int32), usage=jnp.zeros((batch, k), jnp.int32),
                       stays=jnp.zeros((batch,), jnp.int32))

    def observe(self, carry: AACarry, joint: jax.Array, seat: jax.Array) -> AACarry:
        """The carry after a step whose joint action (int32 [B, 2], by seat) was ``joint``: the partner's STAY
        actions counted (:func:`jaxcook.agents.policy.observe_step` calls this in every game loop)."""
        partner = jnp.where(seat == 0, joint[:, 1], joint[:, 0])
        return carry.replace(stays=carry.stays + (partner == Action.STAY).astype(jnp.int32))

    def alignment(self, params: AAParams, state, seat, stays=None) -> tuple[jax.Array, jax.Array]:
        """(features so far [B, 4], convex weights [B, K] of the time-scaled features). Archetypes of five
        columns also read the partner's STAY count ``stays`` [B] (required then)."""
        feats = partner_features(state, seat)
        x = feats
        if params.projector.archetypes.shape[1] == 5:
            if stays is None:
                raise ValueError("these archetypes place partners by their STAY count too: pass stays")
            x = jnp.concatenate([feats, stays.astype(jnp.float32)[:, None]], axis=-1)
        t = jnp.maximum(state.time.astype(jnp.float32), 1.0)[:, None]
        scaled = x * (self.horizon / t)
        w = project(params.projector, scaled.astype(params.projector.archetypes.dtype)).astype(jnp.float32)
        if self.power != 1.0:
            w = w ** self.power
            w = w / jnp.maximum(w.sum(-1, keepdims=True), 1e-30)
        if self.trust > 0:
            c = (t / (t + self.trust)).astype(jnp.float32)  # [B, 1]
            prior = jax.nn.one_hot(self.generalist % self.num_models, self.num_models, dtype=jnp.float32)
            w = c * w + (1.0 - c) * prior
        return feats, w

    def act(self, params: AAParams, obs, state, seat, carry: AACarry, key, env_params):
        feats, w = self.alignment(params, state, seat, carry.stays)
        logits = jax.vmap(lambda p: self.network.apply(p, obs)[0].logits)(params.models)
        logits = jnp.moveaxis(logits, 0, 1)  # [B, K, A]
        k_model, k_act = jax.random.split(key)
        b = seat.shape[0]
        if self.rule == "ema":
            w = (1.0 - self.smoothing) * carry.weights + self.smoothing * w
        if self.rule == "mix":
            probs = jnp.einsum("bk,bka->ba", w, jax.nn.softmax(logits, -1))
            action = jax.random.categorical(k_act, jnp.log(jnp.maximum(probs, 1e-30)))
            model = jnp.argmax(w, -1).astype(jnp.int32)
        else:
            if self.rule == "hysteresis":
                best = jnp.argmax(w, -1).astype(jnp.int32)
                cur_w = jnp.take_along_axis(w, carry.current[:, None], axis=1)[:, 0]
                first = state.time == 0
                model = jnp.where(first | (jnp.max(w, -1) > cur_w + self.margin), best, carry.current)
            else:
                model = jax.random.categorical(k_model, jnp.log(jnp.maximum(w, 1e-30))).astype(jnp.int32)
            chosen = jnp.take_along_axis(logits, model[:, None, None], axis=1)[:, 0]
            action = jax.random.categorical(k_act, chosen)
        started = state.time > 0
        switches = carry.switches + (started & (model != carry.current)).astype(jnp.int32)
        lead_changed = started & (jnp.argmax(w, -1) != jnp.argmax(carry.weights, -1))
        settled_at = jnp.where(lead_changed, state.time.astype(jnp.int32), carry.settled_at)
        usage = carry.usage + jax.nn.one_hot(model, self.num_models, dtype=jnp.int32)
        carry = AACarry(weights=w, current=model.astype(jnp.int32), switches=switches, features=feats,
                        settled_at=settled_at, usage=usage, stays=carry.stays)
        return action.astype(jnp.int32).reshape(b), carry

    def reset(self, carry: AACarry, done):
        fresh = self.init_carry(done.shape[0])
        return jax.tree.map(lambda f, c: jnp.where(done.reshape(done.shape + (1,) * (c.ndim - 1)), f, c),
                            fresh, carry)
