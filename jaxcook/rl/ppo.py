"""PPO, end to end in JAX: ``make_trainer(config, partner)`` returns a :class:`Trainer` of pure functions, ``init(key)``
and ``train_chunk(state, k, partner_params)`` (``collect`` and ``learn`` for one update), to vmap over seeds and jit;
:mod:`jaxcook.rl.runs` drives them over a budget, chunk by chunk.

One update = a rollout of ``rollout_len`` steps in ``num_envs`` games (``lax.scan``), GAE, then
``update_epochs`` passes of ``num_minibatches`` minibatch steps of the clipped PPO objective (Adam, global
gradient clipping, optional linear learning-rate annealing). The reward of each learner seat is
``sparse + f * shaped`` with ``f = max(1 - t / shaping_horizon, 0)`` annealed per update (t = env steps so far),
as in the 2019 paper. Games end only at the horizon, a truncation: the value of the state reached there
bootstraps the return (computed only on the steps where some game ends, outside ``vmap``, so it is free on
the other 399 steps).

Self-play: the learner plays both seats (two data streams per game). Partner play: a population of a policy
(:class:`PartnerSpec`, scheduled by :func:`scheduled_partner`); the learner takes one seat, drawn per episode, the
partner's move taken through :mod:`jaxcook.agents.seats`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxcook.agents.networks import make_network
from jaxcook.agents.policy import NetworkPolicy, observe_step
from jaxcook.agents.seats import joint_action, observe_all, observers, seat_view
from jaxcook.env import EnvSpec
from jaxcook.env.types import EVENT_TYPES, NUM_EVENTS
from jaxcook.io.config import build_config


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static hyperparameters (hashable). Build with :func:`ppo_config` to get unknown-key errors."""

    layout: str = "cramped_room"
    rules: str = "2019"
    obs: str = "featurized96"
    network: str = "mlp"  # "mlp" (featurized vectors) or "cnn" (lossless grids)
    # the defaults since 2026-12-21 (measured in docs/trainer.md): many small updates (16 envs x 100 steps, 40
    # minibatches of 320 samples a rollout) reach a competent cramped_room agent in ~1/4 of the env steps the
    # earlier 32 x 400 x (128, 128) defaults took, and gamma 0.97 over a 500k run (shaped reward gone by its end)
    # in about half of what remained; runs saved before keep their own config
    hidden: tuple[int, ...] = (64, 64)
    num_envs: int = 16
    rollout_len: int = 100
    total_env_steps: int = 500_000
    update_epochs: int = 4
    num_minibatches: int = 10
    # how each epoch deals the batch into minibatches: "steps", a permutation of the rollout's time steps, each
    # minibatch holding every stream at rollout_len / num_minibatches of them (a sort of rollout_len keys: on CPU
    # a sort of the whole batch costs ~10 ms an epoch at 25,600 samples); "samples", a uniform permutation of
    # all samples (the runs saved before this field)
    shuffle: str = "steps"
    lr: float = 1e-3
    anneal_lr: bool = True
    gamma: float = 0.97
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    shaping_horizon: int = 500_000  # env steps over which the shaped-reward factor falls from 1 to 0
    team_shaping: bool = True  # each seat gets both players' shaped reward (2019) or only its own
    checkpoint_fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    # partner play: (start, end) env steps over which the chance that an episode's partner is the learner
    # itself falls linearly from 1 to 0 (the 2019 PPO_BC self-play warm-up); (0, 0) = always the partner
    self_play_mix: tuple[int, int] = (0, 0)
    # partner play: which partner of the population plays when (see :func:`scheduled_partner`). "episode":
    # every env group draws a partner uniformly each episode; "block": each partner in turn for one
    # consecutive block of updates, never revisited (the player-style study); "cycle": partners in turn,
    # ``partner_rounds`` times round the population
    partner_schedule: str = "episode"
    partner_rounds: int = 4
    horizon: int = 400
    cook_time: int = 20
    # biased agents (HSP, Yu et al. 2023): "hsp" adds to each player's reward a weighted count of its own events
    # (:data:`HSP_EVENTS`: one favoured at +biased_scale, seed s favouring event s mod 5, one avoided at
    # -biased_scale, drawn; a seed is one biased agent; its weights are in its checkpoints' metadata); "none": the
    # game's reward only
    biased_reward: str = "none"
    biased_scale: float = 10.0

    @property
    def env_spec(self) -> EnvSpec:
        """What the learner plays in (stored whole in every checkpoint and the run's ``run.json``)."""
        return EnvSpec(self.layout, self.rules, self.horizon, self.cook_time, self.obs)

    @property
    def steps_per_update(self) -> int:
        return self.num_envs * self.rollout_len

    @property
    def num_updates(self) -> int:
        return max(1, self.total_env_steps // self.steps_per_update)

    @property
    def checkpoint_updates(self) -> tuple[int, ...]:
        """Update indices (0-based) after which a checkpoint is kept; the last one is the final update."""
        n = self.num_updates
        return tuple(sorted({min(n - 1, max(0, math.ceil(f * n - 1e-9) - 1)) for f in self.checkpoint_fractions}))

    def validate(self, self_play: bool = True) -> PPOConfig:
        for name in ("num_envs", "rollout_len", "total_env_steps", "update_epochs", "num_minibatches", "horizon",
                     "cook_time"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("lr", "clip_eps", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("ent_coef", "vf_coef", "shaping_horizon"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not (0 < self.gamma <= 1 and 0 <= self.gae_lambda <= 1):
            raise ValueError(f"gamma must be in (0, 1] and gae_lambda in [0, 1], got {self.gamma}, {self.gae_lambda}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden is one or more layer widths >= 1, got {self.hidden}")
        streams = self.num_envs * (2 if self_play else 1)
        if (streams * self.rollout_len) % self.num_minibatches:
            raise ValueError(
                f"num_minibatches={self.num_minibatches} must divide the batch of {streams * self.rollout_len} samples"
            )
        if any(not 0 < f <= 1 for f in self.checkpoint_fractions):
            raise ValueError(f"checkpoint_fractions must be in (0, 1], got {self.checkpoint_fractions}")
        if self.network == "cnn" and not self.obs.startswith("lossless"):
            raise ValueError(f"the cnn network takes a lossless grid observation, not {self.obs!r}")
        if len(self.self_play_mix) != 2 or not 0 <= self.self_play_mix[0] <= self.self_play_mix[1]:
            raise ValueError(
                f"self_play_mix is (start, end) env steps with 0 <= start <= end, got {self.self_play_mix}")
        if self.shuffle not in SHUFFLES:
            raise ValueError(f"unknown shuffle {self.shuffle!r}; use one of {SHUFFLES}")
        if self.shuffle == "steps" and self.rollout_len % self.num_minibatches:
            raise ValueError(f"shuffle='steps' deals whole time steps: num_minibatches={self.num_minibatches} must "
                             f"divide rollout_len={self.rollout_len}")
        if self.partner_schedule not in PARTNER_SCHEDULES:
            raise ValueError(f"unknown partner_schedule {self.partner_schedule!r}; use one of {PARTNER_SCHEDULES}")
        if self.partner_schedule == "cycle" and self.partner_rounds < 2:
            raise ValueError(
                f"a cycle schedule goes round the partners >= 2 times, got partner_rounds={self.partner_rounds}")
        if self.network == "mlp" and not self.obs.startswith("featurized"):
            raise ValueError(f"the mlp network takes a featurized observation, not {self.obs!r}")
        if self.biased_reward not in BIASED_REWARDS:
            raise ValueError(f"unknown biased_reward {self.biased_reward!r}; use one of {BIASED_REWARDS}")
        return self


PARTNER_SCHEDULES = ("episode", "block", "cycle")
SHUFFLES = ("samples", "steps")
BIASED_REWARDS = ("none", "hsp")
#: the events a biased (HSP) agent's reward weighs: potting, fetching a needed dish, plating, serving, and putting
#: an onion down while the pots are full. Each is limited by the game (an onion a pot can take, a soup to plate, a
#: dish while none waits on a counter), so no weight pays for a loop of pick-up and put-down (plain pick-ups and
#: drops would: their biased agents never cook)
HSP_EVENTS = ("potting_onion", "useful_dish_pickup", "soup_pickup", "soup_delivery", "useful_onion_drop")


def hsp_weights(key: jax.Array, scale: float, favoured: jax.Array) -> jax.Array:
    """float32 [NUM_EVENTS]: one biased agent's event weights: :data:`HSP_EVENTS` ``[favoured]`` at +scale and
    another of them, drawn with ``key``, at -scale; every other event 0. One favoured and one avoided event per
    agent spreads a handful of agents over styles (only serving, never potting, ...), where independent draws per
    event mostly land on agents that avoid potting and so do little at all."""
    idx = jnp.asarray([EVENT_TYPES.index(e) for e in HSP_EVENTS])
    n = len(HSP_EVENTS)
    favoured = jnp.asarray(favoured, jnp.int32) % n
    avoided = (favoured + 1 + jax.random.randint(key, (), 0, n - 1)) % n
    return jnp.zeros((NUM_EVENTS,), jnp.float32).at[idx[favoured]].set(scale).at[idx[avoided]].set(-scale)


def scheduled_partner(update, num_updates: int, size: int, rounds: int) -> jax.Array:
    """The partner (0..size-1) of update ``update`` (0-based) of ``num_updates`` under a sequential schedule:
    the updates are cut into ``size * rounds`` equal consecutive visits (the last absorbs the remainder) and
    visit ``v`` plays partner ``v % size``; ``rounds=1`` is the "block" schedule."""
    visits = size * rounds
    visit = jnp.minimum(jnp.asarray(update, jnp.int32) * visits // max(num_updates, 1), visits - 1)
    return (visit % size).astype(jnp.int32)


def ppo_config(**overrides) -> PPOConfig:
    """A validated :class:`PPOConfig`; an unknown key raises ValueError naming it."""
    return build_config(PPOConfig, "PPO", overrides)


@dataclasses.dataclass(frozen=True)
class PartnerSpec:
    """The static half of a partner population: one :class:`~jaxcook.agents.policy.Policy` and its size.

    The data half is the population's params, stacked along a leading axis of size ``size`` (``()`` for
    params-free policies such as the scripted cook, with ``size=1``). Envs are split into ``size`` equal
    groups and each episode a random permutation assigns partners to groups, so every env meets a uniformly
    drawn partner per episode while each partner's forward pass stays one batched call
    (``num_envs % size == 0``). A policy with memory (e.g. the BC "unstuck" rule) keeps it per env.
    """

    policy: Any
    size: int
    # the partner params are :class:`Seated` (the policy's params and each slot's seat): a partner whose play
    # depends on its seat (a role it took in self-play) is met in the seat it plays that role in. The seats are
    # data, so pools that differ only in them share one compiled program
    seated: bool = False

    @classmethod
    def of_network(cls, network, obs: str, size: int, seated: bool = False) -> PartnerSpec:
        """A population of one network reading ``obs`` (e.g. self-play checkpoints), sampled each step."""
        return cls(policy=NetworkPolicy(network, obs), size=size, seated=seated)


@struct.dataclass
class Seated:
    """A seated partner population's params (:attr:`PartnerSpec.seated`): build with :func:`seated`."""

    params: Any  # the policy's params, stacked over the slots
    seats: jax.Array  # int32 [size]: the partner's seat in each slot (0 or 1; -1: drawn per episode)


def seated(params, seats) -> Seated:
    """:class:`Seated` partner params, the seats checked: one per slot (the params' leading axis), each 0, 1 or -1."""
    seats = [int(x) for x in seats]
    leaves = jax.tree.leaves(params)
    size = leaves[0].shape[0] if leaves else len(seats)
    if len(seats) != size or any(x not in (-1, 0, 1) for x in seats):
        raise ValueError(f"seats gives each of the {size} partners a seat in {{-1, 0, 1}}, got {tuple(seats)}")
    return Seated(params=params, seats=jnp.asarray(seats, jnp.int32))


class Transition(NamedTuple):
    """One step of one data stream; every field has leading axes [T, S] in a rollout."""

    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    done: jax.Array  # the game reached its horizon on this step (truncation)
    bootstrap: jax.Array  # value of the state reached on a done step (0 elsewhere)


def gae(tr: Transition, last_value: jax.Array, gamma: float, lam: float) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation over [T, S]; a done step bootstraps with ``tr.bootstrap`` and stops
    the advantage from flowing across the episode boundary. Returns (advantages, value targets)."""

    def back(carry, t):
        next_adv, next_value = carry
        value_after = jnp.where(t.done, t.bootstrap, next_value)
        delta = t.reward + gamma * value_after - t.value
        adv = delta + gamma * lam * jnp.where(t.done, 0.0, next_adv)
        return (adv, t.value), adv

    _, adv = jax.lax.scan(back, (jnp.zeros_like(last_value), last_value), tr, reverse=True)
    return adv, adv + tr.value


def ppo_loss(params, apply_fn, batch: Transition, adv: jax.Array, targets: jax.Array, config: PPOConfig):
    """Clipped surrogate + clipped value loss - entropy bonus; returns (loss, metrics)."""
    dist, value = apply_fn(params, batch.obs)
    log_prob = dist.log_prob(batch.action)
    ratio = jnp.exp(log_prob - batch.log_prob)
    adv_n = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = -jnp.minimum(ratio * adv_n, jnp.clip(ratio, 1 - config.clip_eps, 1 + config.clip_eps) * adv_n).mean()
    v_clipped = batch.value + jnp.clip(value - batch.value, -config.clip_eps, config.clip_eps)
    v_loss = 0.5 * jnp.maximum((value - targets) ** 2, (v_clipped - targets) ** 2).mean()
    entropy = dist.entropy().mean()
    loss = pg + config.vf_coef * v_loss - config.ent_coef * entropy
    return loss, {"policy_loss": pg, "value_loss": v_loss, "entropy": entropy,
                  "approx_kl": ((ratio - 1) - jnp.log(ratio)).mean()}


@struct.dataclass
class TrainState:
    params: Any
    opt_state: Any
    env_state: Any
    obs: jax.Array
    key: jax.Array
    update: jax.Array  # int32: updates done
    seat: jax.Array  # int32 [N]: the learner's seat per env (partner play; 0 in self-play)
    partner_perm: jax.Array  # int32 [P]: partner of each env group this episode (partner play)
    partner_carry: Any  # the partner policy's per-env memory (partner play; () when it has none)
    self_partner: jax.Array  # bool [N]: this episode the partner seat is the learner itself (self_play_mix)
    # float32 [N]: the sparse return of each env's last finished game (0 before its first): the training curve
    # (``episode_return``) is its mean after each update, so an update that ends no game (a rollout shorter
    # than the horizon) still reports the return its learner last reached, as JaxMARL's
    # ``returned_episode_returns`` does
    last_return: jax.Array
    # float32 [NUM_EVENTS]: this learner's biased-reward weights (``biased_reward="hsp"``; ``()`` otherwise, so the
    # state of an ordinary run is what it was before the field)
    event_weights: Any = ()


def _permutation(key: jax.Array, size: int) -> jax.Array:
    """A uniform random permutation of 0..size-1 (argsort of uniforms: no data-dependent loop)."""
    return jnp.argsort(jax.random.uniform(key, (size,))).astype(jnp.int32)


def self_play_chance(env_steps: jax.Array, mix: tuple[int, int]) -> jax.Array:
    """Chance that an episode's partner is the learner itself: 1 until ``mix[0]``, 0 from ``mix[1]``."""
    start, end = mix
    if end <= 0:
        return jnp.float32(0.0)
    t = env_steps.astype(jnp.float32)
    return jnp.clip((end - t) / max(end - start, 1), 0.0, 1.0)


def shaping_factor(env_steps: jax.Array, horizon: int) -> jax.Array:
    if horizon <= 0:
        return jnp.float32(0.0)
    return jnp.maximum(1.0 - env_steps.astype(jnp.float32) / horizon, 0.0)


def program_options(part: str) -> dict:
    """XLA options for the trainer's jitted programs (``jax.jit(..., compiler_options=...)``), on CPU only (``{}``
    on other backends): ``"init"`` runs once, so it compiles without optimisation (3.5 -> 1.9 s); ``"chunk"``
    (the training updates) leaves its dots to XLA's own CPU emitter instead of YNNPACK fusions (~15% less compile
    for the same speed on these small layers). Measured in docs/trainer.md."""
    if jax.default_backend() != "cpu":
        return {}
    return {"init": {"xla_backend_optimization_level": 0},
            "chunk": {"xla_cpu_experimental_ynn_fusion_type": ""}}[part]


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    total = config.num_updates * config.update_epochs * config.num_minibatches
    lr = optax.linear_schedule(config.lr, 0.0, total) if config.anneal_lr else config.lr
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(lr, eps=1e-5))


def checkpoint_slots(start, num_updates: int, checkpoint_updates):
    """Where a chunk of ``num_updates`` updates from update ``start`` keeps its checkpoints: ``(index, inside)``, for
    every checkpoint slot the update within the chunk that holds it (clipped into the chunk) and whether it falls in
    the chunk at all. Arrays in, arrays out (jnp in a program, numpy on the host): the one selection of both chunk
    drivers (:mod:`jaxcook.rl.chunks`)."""
    xp = np if isinstance(checkpoint_updates, np.ndarray) and not isinstance(start, jax.Array) else jnp
    idx = checkpoint_updates - start
    return xp.clip(idx, 0, num_updates - 1), (idx >= 0) & (idx < num_updates)


class Trainer(NamedTuple):
    """The pure functions of one PPO config (see :func:`make_train`); ``collect`` and ``learn`` are the two halves
    of an update (``learn(*collect(state, partner_params))`` is one update), for drivers that compile them apart."""

    init: Callable
    train_chunk: Callable
    network: Any
    collect: Callable
    learn: Callable


def make_train(config: PPOConfig, partner: PartnerSpec | None = None) -> tuple[Callable, Callable, Callable]:
    """``(init, train_chunk, network)`` of :func:`make_trainer`."""
    t = make_trainer(config, partner)
    return t.init, t.train_chunk, t.network


def make_trainer(config: PPOConfig, partner: PartnerSpec | None = None) -> Trainer:
    """PPO in self-play (``partner=None``) or against a frozen partner population. Returns a :class:`Trainer`:

    * ``init(key) -> TrainState``
    * ``train_chunk(state, num_updates, partner_params=None) -> (state, metrics, checkpoints)``: run
      ``num_updates`` updates (static); metrics have a leading update axis; ``checkpoints`` holds the params
      after each update of ``config.checkpoint_updates`` that falls in this chunk (``mask`` says which).
    * ``network``, the flax module (``network.apply(params, obs) -> (distribution, value)``).
    * ``collect(state, partner_params) -> (state, batch)`` and ``learn(state, batch) -> (state, (metrics,
      params))``: the rollout and the PPO epochs of one update (``train_chunk`` scans the two).

    ``jax.vmap`` over keys/states gives independent seeds with identical compiled code.

    Long: on purpose (PureJaxRL's ``make_train`` shape): one closure over the config's static choices (self-play or
    a partner, its schedule, the mix, HSP weights, shapes), whose inner functions (``rollout``, its ``step``,
    ``partner_actions``, ``learn``, ``update_step``) are each short; split into module functions they would pass a
    dozen static values around, and the compiled programs must stay the ones every saved run was trained with.
    """
    self_play = partner is None
    config = config.validate(self_play)
    env, env_params = config.env_spec.env(), config.env_spec.params()
    network = make_network(config.network, hidden=config.hidden)
    tx = make_optimizer(config)
    n = config.num_envs
    s = n * 2 if self_play else n
    ckpt_updates = jnp.asarray(config.checkpoint_updates, jnp.int32)
    mix = config.self_play_mix[1] > 0
    biased = config.biased_reward == "hsp"
    sequential = partner is not None and config.partner_schedule != "episode"
    if partner is not None:
        if n % partner.size and not sequential:
            raise ValueError(f"num_envs={n} must be a multiple of the partner population size {partner.size} "
                             "(with the per-episode schedule every env group has its own partner)")
        rounds = 1 if config.partner_schedule == "block" else config.partner_rounds
        if sequential and config.num_updates < partner.size * rounds:
            raise ValueError(f"a {config.partner_schedule} schedule over {partner.size} partners x {rounds} round(s) "
                             f"needs >= {partner.size * rounds} updates; the run has {config.num_updates}")
        policy = partner.policy
        partner_obs = observers(policy)  # {} for a policy that reads the state
        # env groups, one partner each; a sequential schedule whose pool does not divide the envs plays its
        # one partner of the update as a single group
        groups = partner.size if n % partner.size == 0 else 1
        g = n // groups

    def apply_fn(params, obs):
        return network.apply(params, obs)

    def init(key):
        seed_key = key
        k_net, k_env, key = jax.random.split(key, 3)
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_env, n), env_params)
        params = network.init(k_net, obs[0, 0][None])
        k_seat, k_perm, key = jax.random.split(key, 3)
        if partner is None:
            seat, perm, pcarry = jnp.zeros((n,), jnp.int32), jnp.zeros((1,), jnp.int32), ()
        else:
            seat = jax.random.randint(k_seat, (n,), 0, 2, dtype=jnp.int32)
            perm = _permutation(k_perm, partner.size)
            pcarry = policy.init_carry(n)
        self_partner = jnp.full((n,), mix and partner is not None)
        # the favoured event by seed (seed_keys' threefry key of seed s ends in s: seeds in a row favour each event in
        # turn), the avoided one drawn
        weights = hsp_weights(jax.random.fold_in(key, 7), config.biased_scale, seed_key[-1]) if biased else ()
        return TrainState(params=params, opt_state=tx.init(params), env_state=env_state, obs=obs, key=key,
                          update=jnp.int32(0), seat=seat, partner_perm=perm, partner_carry=pcarry,
                          self_partner=self_partner, last_return=jnp.zeros((n,), jnp.float32),
                          event_weights=weights)

    def unseat(partner_params):
        """(the partner policy's params, each slot's seat or None)."""
        if partner is not None and partner.seated:
            return partner_params.params, partner_params.seats
        return partner_params, None

    def slot_seats(seat, perm, seats):
        """The learner's seats with the partner slots' fixed seats applied (a seated pool; as drawn else)."""
        if seats is None:
            return seat
        fixed = seats[perm[jnp.arange(n) // g]]  # each env's partner's seat
        return jnp.where(fixed >= 0, 1 - fixed, seat).astype(jnp.int32)

    def learner_view(obs, seat):
        """[N, 2, ...] -> the learner's streams: both seats (self-play) or its seat per env."""
        if self_play:
            return obs.reshape((s,) + obs.shape[2:])
        return seat_view(obs, seat)

    def partner_actions(partner_params, env_state, seat, perm, pcarry, key):
        """The partner seat's actions: each env group's partner (perm) acts on its batch of envs."""
        pseat = 1 - seat
        if partner_obs:
            pobs = seat_view(observe_all(partner_obs, env_state, env_params)[policy.obs], pseat)
        else:
            pobs = jnp.zeros((n,), jnp.int8)
        to_groups = lambda x: x.reshape((groups, g) + x.shape[1:])
        group_params = jax.tree.map(lambda p: p[perm[:groups]], partner_params)
        keys = jax.random.split(key, groups)
        act = lambda p, o, st, se, c, k: policy.act(p, o if partner_obs else None, st, se, c, k, env_params)
        actions, pcarry = jax.vmap(act)(group_params, to_groups(pobs), jax.tree.map(to_groups, env_state),
                                        to_groups(pseat), jax.tree.map(to_groups, pcarry), keys)
        return actions.reshape(n), jax.tree.map(lambda x: x.reshape((n,) + x.shape[2:]), pcarry)

    def rollout(ts: TrainState, partner_params):
        partner_params, seats = unseat(partner_params)
        if seats is not None:  # games at their first step (the run's first, or one after the horizon) take their seats
            ts = ts.replace(seat=jnp.where(ts.env_state.time == 0, slot_seats(ts.seat, ts.partner_perm, seats),
                                           ts.seat))
        f = shaping_factor(ts.update * config.steps_per_update, config.shaping_horizon)
        p_self = self_play_chance(ts.update * config.steps_per_update, config.self_play_mix)
        if sequential:  # the whole batch plays this update's partner
            ts = ts.replace(partner_perm=jnp.full((partner.size,), scheduled_partner(
                ts.update, config.num_updates, partner.size, rounds), jnp.int32))

        def step(carry, _):
            env_state, obs, key, seat, perm, pcarry, self_partner, last_return = carry
            key, k_act, k_env, k_partner, k_seat, k_perm = jax.random.split(key, 6)
            if mix:
                k_partner, k_self, k_mix = jax.random.split(k_partner, 3)
            flat = learner_view(obs, seat)
            dist, value = apply_fn(ts.params, flat)
            action = dist.sample(seed=k_act)
            log_prob = dist.log_prob(action)
            if self_play:
                joint = action.reshape(n, 2)
            else:
                other, pcarry = partner_actions(partner_params, env_state, seat, perm, pcarry, k_partner)
                if mix:  # the learner itself in the partner seat (no training data from that seat)
                    mirror = learner_view(obs, 1 - seat)
                    other = jnp.where(self_partner, apply_fn(ts.params, mirror)[0].sample(seed=k_self), other)
                joint = joint_action(seat, action, other)
                pcarry = observe_step(policy, pcarry, joint, 1 - seat)
            # the reached state's observation is computed once: the next observation where the game goes on, the
            # bootstrap's where it ended (the start state's is a constant)
            nxt_obs, env_state, _, done, info, final_obs = jax.vmap(
                env.step_with_final_observation, in_axes=(0, 0, 0, None))(
                jax.random.split(k_env, n), env_state, joint.astype(jnp.int32), env_params)  # self-play's: int32
            sparse = jnp.sum(info.sparse_by_player, axis=-1)  # the team's reward
            shaped_seats = info.shaped_by_player  # [N, 2]
            if config.team_shaping:
                shaped_seats = jnp.broadcast_to(jnp.sum(shaped_seats, -1, keepdims=True), (n, 2))
            seat_reward = f * shaped_seats
            if biased:  # each player's own events, weighted (not annealed: the bias is the agent's character)
                seat_reward = seat_reward + info.events.astype(jnp.float32) @ ts.event_weights
            if self_play:
                reward = (sparse[:, None] + seat_reward).reshape(s)
                done_s = jnp.repeat(done, 2)
            else:
                reward = sparse + jnp.take_along_axis(seat_reward, seat[:, None], axis=1)[:, 0]
                done_s = done

            def final_values(_):
                return apply_fn(ts.params, learner_view(final_obs, seat))[1]

            bootstrap = jax.lax.cond(jnp.any(done), final_values, lambda _: jnp.zeros((s,)), None)
            tr = Transition(obs=flat, action=action, log_prob=log_prob, value=value, reward=reward,
                            done=done_s, bootstrap=jnp.where(done_s, bootstrap, 0.0))
            if not self_play:  # a new episode: a new partner per group and a new seat per env
                if not sequential:
                    perm = jnp.where(jnp.any(done), _permutation(k_perm, partner.size), perm)
                new_seat = slot_seats(jax.random.randint(k_seat, (n,), 0, 2, dtype=jnp.int32), perm, seats)
                seat = jnp.where(done, new_seat, seat)
                pcarry = policy.reset(pcarry, done)
                if mix:
                    self_partner = jnp.where(done, jax.random.uniform(k_mix, (n,)) < p_self, self_partner)
            last_return = jnp.where(done, info.final_state.sparse_return.astype(jnp.float32), last_return)
            stats = {"sparse": jnp.sum(info.sparse_by_player), "shaped": jnp.sum(info.shaped_by_player),
                     "episodes": jnp.sum(done)}
            return (env_state, nxt_obs, key, seat, perm, pcarry, self_partner, last_return), (tr, stats)

        carry0 = (ts.env_state, ts.obs, ts.key, ts.seat, ts.partner_perm, ts.partner_carry, ts.self_partner,
                  ts.last_return)
        partner_now = ts.partner_perm[0] if sequential else jnp.int32(-1)
        (env_state, obs, key, seat, perm, pcarry, self_partner, last_return), (traj, stats) = jax.lax.scan(
            step, carry0, None, length=config.rollout_len)
        last_value = apply_fn(ts.params, learner_view(obs, seat))[1]
        ts = ts.replace(env_state=env_state, obs=obs, key=key, seat=seat, partner_perm=perm, partner_carry=pcarry,
                        self_partner=self_partner, last_return=last_return)
        return ts, traj, last_value, stats, (f, p_self, partner_now)

    def collect(ts: TrainState, partner_params):
        """One rollout: (state moved on, batch) with batch = (trajectory, last value, stats, schedule values)."""
        ts, traj, last_value, stats, extras = rollout(ts, partner_params)
        return ts, (traj, last_value, stats, extras)

    def learn(ts: TrainState, batch):
        """The PPO epochs on one rollout's batch: (state with new params, (metrics, params))."""
        traj, last_value, stats, (f, p_self, partner_now) = batch
        adv, targets = gae(traj, last_value, config.gamma, config.gae_lambda)
        batch_size = config.rollout_len * s
        by_step = config.shuffle == "steps"
        data = (traj, adv, targets)  # [T, S, ...]
        if not by_step:
            data = jax.tree.map(lambda x: x.reshape((batch_size,) + x.shape[2:]), data)

        def epoch(carry, key):
            params, opt_state = carry
            if by_step:  # whole time steps: [T, S, ...] -> [M, T / M * S, ...]
                perm = _permutation(key, config.rollout_len)
                mbs = jax.tree.map(lambda x: x[perm].reshape((config.num_minibatches, -1) + x.shape[2:]), data)
            else:
                perm = jax.random.permutation(key, batch_size)
                mbs = jax.tree.map(lambda x: x[perm].reshape((config.num_minibatches, -1) + x.shape[1:]), data)

            def minibatch(carry, mb):
                params, opt_state = carry
                tr, a, t = mb
                (_, m), grads = jax.value_and_grad(ppo_loss, has_aux=True)(params, apply_fn, tr, a, t, config)
                upd, opt_state = tx.update(grads, opt_state, params)
                return (optax.apply_updates(params, upd), opt_state), m

            (params, opt_state), m = jax.lax.scan(minibatch, (params, opt_state), mbs)
            return (params, opt_state), m

        key, k_epochs = jax.random.split(ts.key)
        (params, opt_state), losses = jax.lax.scan(
            epoch, (ts.params, ts.opt_state), jax.random.split(k_epochs, config.update_epochs))
        ts = ts.replace(params=params, opt_state=opt_state, key=key, update=ts.update + 1)
        metrics = {
            "env_steps": ts.update * config.steps_per_update,
            "episode_return": jnp.mean(ts.last_return),
            "episodes": stats["episodes"].sum(),
            "sparse_per_game": stats["sparse"].sum() * config.horizon / config.steps_per_update,
            "shaped_per_game": stats["shaped"].sum() * config.horizon / config.steps_per_update,
            "shaping_factor": f,
            "self_play_chance": p_self,
            "partner": partner_now,  # the scheduled partner of this update (-1: drawn per episode)
            **jax.tree.map(jnp.mean, losses),
        }
        return ts, (metrics, params)

    def update_step(ts: TrainState, partner_params):
        return learn(*collect(ts, partner_params))

    def train_chunk(ts: TrainState, num_updates: int, partner_params=None):
        if (partner_params is None) != self_play:
            raise ValueError("partner_params are required with a partner population, and only then")
        start = ts.update
        ts, (metrics, params_seq) = jax.lax.scan(lambda t, _: update_step(t, partner_params), ts, None,
                                                 length=num_updates)
        # keep only the params at checkpoint updates that fall in this chunk
        index, inside = checkpoint_slots(start, num_updates, ckpt_updates)
        ckpts = jax.tree.map(lambda p: p[index], params_seq)
        return ts, metrics, {"params": ckpts, "mask": inside, "update": ckpt_updates}

    return Trainer(init, train_chunk, network, collect, learn)
