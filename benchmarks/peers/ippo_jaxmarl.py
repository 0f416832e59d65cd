"""IPPO on JaxMARL's Overcooked, the peer of ``benchmarks/ppo_throughput.py``.

JaxMARL's own IPPO script (``baselines/IPPO/ippo_ff_overcooked.py`` in its repository) is not in the ``jaxmarl``
package on PyPI, so this is an independent implementation of the same algorithm (PureJaxRL-style PPO, one
shared feed-forward actor-critic for both agents, each agent's flattened 5 x 4 x 26 grid observation as input)
with the hyperparameters of JaxMARL's published ``ippo_ff_overcooked.yaml``: 16 envs x 128 steps, 4 epochs x 4
minibatches, Adam 2.5e-4 annealed, clip 0.2, entropy 0.01, value 0.5, grad norm 0.5, gamma 0.99, lambda 0.95,
2 x 64 tanh actor and critic, reward = sparse + shaped annealed to 0 over 2.5M env steps. Only the env and its
``LogWrapper`` come from ``jaxmarl`` (0.2.0). One env step = one joint transition (both agents act).

``make_ippo(layout, **overrides)`` returns ``(init(key) -> runner, update(runner, n) -> (runner, mean
returned-episode return per update))``; the whole update is one ``jit``.
"""

from __future__ import annotations

import contextlib
import sys
import warnings
from typing import NamedTuple

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.linen.initializers import constant, orthogonal
from flax.training.train_state import TrainState

CONFIG = {"lr": 2.5e-4, "num_envs": 16, "num_steps": 128, "update_epochs": 4, "num_minibatches": 4,
          "gamma": 0.99, "gae_lambda": 0.95, "clip_eps": 0.2, "ent_coef": 0.01, "vf_coef": 0.5,
          "max_grad_norm": 0.5, "shaping_horizon": 2.5e6, "total_timesteps": 5e6}


class _ActorCritic(nn.Module):
    action_dim: int

    @nn.compact
    def __call__(self, x):
        def tower(h, out, scale):
            for _ in range(2):
                h = nn.tanh(nn.Dense(64, kernel_init=orthogonal(np.sqrt(2)), bias_init=constant(0.0))(h))
            return nn.Dense(out, kernel_init=orthogonal(scale), bias_init=constant(0.0))(h)

        return distrax.Categorical(logits=tower(x, self.action_dim, 0.01)), tower(x, 1, 1.0)[..., 0]


class _Step(NamedTuple):
    done: jax.Array
    action: jax.Array
    value: jax.Array
    reward: jax.Array
    log_prob: jax.Array
    obs: jax.Array
    returned: jax.Array  # episode return where an episode ended (LogWrapper), else 0
    ended: jax.Array


def make_ippo(layout: str = "cramped_room", **overrides):
    cfg = {**CONFIG, **overrides}
    with contextlib.redirect_stdout(sys.stderr), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import jaxmarl
        from jaxmarl.environments.overcooked import overcooked_layouts
        from jaxmarl.wrappers.baselines import LogWrapper

        env = LogWrapper(jaxmarl.make("overcooked", layout=overcooked_layouts[layout]))
    agents = env.agents
    n_envs, n_steps, n_mb = cfg["num_envs"], cfg["num_steps"], cfg["num_minibatches"]
    n_actors = len(agents) * n_envs
    num_updates = int(cfg["total_timesteps"] // (n_envs * n_steps))
    net = _ActorCritic(env.action_space(agents[0]).n)
    obs_dim = int(np.prod(env.observation_space(agents[0]).shape))

    def lr(count):
        return cfg["lr"] * (1.0 - (count // (n_mb * cfg["update_epochs"])) / num_updates)

    tx = optax.chain(optax.clip_by_global_norm(cfg["max_grad_norm"]), optax.adam(lr, eps=1e-5))

    def stack(d):  # {agent: [E, ...]} -> [A * E, ...]
        return jnp.concatenate([d[a].reshape((n_envs, -1)) for a in agents]).squeeze()

    def init(key):
        k_net, k_env, k_run = jax.random.split(key, 3)
        params = net.init(k_net, jnp.zeros((obs_dim,)))
        ts = TrainState.create(apply_fn=net.apply, params=params, tx=tx)
        obs, state = jax.vmap(env.reset)(jax.random.split(k_env, n_envs))
        return ts, state, obs, k_run, jnp.zeros((), jnp.int32)

    def update(runner, _):
        ts, state, obs, key, count = runner

        def env_step(carry, _):
            ts, state, obs, key, count = carry
            key, k_act, k_step = jax.random.split(key, 3)
            x = stack(obs).reshape((n_actors, obs_dim))
            pi, value = net.apply(ts.params, x)
            action = pi.sample(seed=k_act)
            acts = {a: action[i * n_envs:(i + 1) * n_envs] for i, a in enumerate(agents)}
            obs, state, reward, done, info = jax.vmap(env.step)(jax.random.split(k_step, n_envs), state, acts)
            anneal = jnp.maximum(0.0, 1.0 - count * n_envs / cfg["shaping_horizon"])
            r = stack(reward) + anneal * stack(info["shaped_reward"])
            ended = info["returned_episode"].T.reshape(-1)
            step = _Step(stack(done), action, value, r, pi.log_prob(action), x,
                         info["returned_episode_returns"].T.reshape(-1) * ended, ended)
            return (ts, state, obs, key, count + 1), step

        (ts, state, obs, key, count), traj = jax.lax.scan(env_step, (ts, state, obs, key, count), None, n_steps)
        _, last_val = net.apply(ts.params, stack(obs).reshape((n_actors, obs_dim)))

        def gae_step(carry, t):
            gae, next_value = carry
            delta = t.reward + cfg["gamma"] * next_value * (1 - t.done) - t.value
            gae = delta + cfg["gamma"] * cfg["gae_lambda"] * (1 - t.done) * gae
            return (gae, t.value), gae

        _, adv = jax.lax.scan(gae_step, (jnp.zeros_like(last_val), last_val), traj, reverse=True)
        targets = adv + traj.value

        def epoch(carry, _):
            ts, key = carry
            key, k_perm = jax.random.split(key)
            batch = jax.tree.map(lambda v: v.reshape((n_steps * n_actors,) + v.shape[2:]), (traj, adv, targets))
            perm = jax.random.permutation(k_perm, n_steps * n_actors)
            mbs = jax.tree.map(lambda v: v[perm].reshape((n_mb, -1) + v.shape[1:]), batch)

            def minibatch(ts, mb):
                t, a, tg = mb

                def loss(params):
                    pi, value = net.apply(params, t.obs)
                    vclip = t.value + jnp.clip(value - t.value, -cfg["clip_eps"], cfg["clip_eps"])
                    vloss = 0.5 * jnp.maximum((value - tg) ** 2, (vclip - tg) ** 2).mean()
                    ratio = jnp.exp(pi.log_prob(t.action) - t.log_prob)
                    an = (a - a.mean()) / (a.std() + 1e-8)
                    ploss = -jnp.minimum(ratio * an, jnp.clip(ratio, 1 - cfg["clip_eps"], 1 + cfg["clip_eps"]) * an)
                    return ploss.mean() + cfg["vf_coef"] * vloss - cfg["ent_coef"] * pi.entropy().mean()

                return ts.apply_gradients(grads=jax.grad(loss)(ts.params)), None

            ts, _ = jax.lax.scan(minibatch, ts, mbs)
            return (ts, key), None

        (ts, key), _ = jax.lax.scan(epoch, (ts, key), None, cfg["update_epochs"])
        mean_return = jnp.sum(traj.returned) / jnp.maximum(jnp.sum(traj.ended), 1)
        return (ts, state, obs, key, count), mean_return

    def run(runner, n: int):
        return jax.lax.scan(update, runner, None, n)

    return init, run, cfg
