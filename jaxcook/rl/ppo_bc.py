"""PPO_BC (Carroll et al. 2019's human-aware PPO): PPO whose partner is a frozen behaviour-cloned human model.

The partner plays as the reference BC agent does (:class:`~jaxcook.agents.policy.BCPolicy`: sampled actions,
the "unstuck" rule); the learner takes a random seat each episode. Several BC models (e.g. one per player
style, or skill checkpoints) form a partner population drawn uniformly per episode. The optional self-play
warm-up (``PPOConfig.self_play_mix``) lets the learner partner itself early on, as the 2019 runs could.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp

from jaxcook.agents.policy import BCPolicy
from jaxcook.env.layouts import canonical_name
from jaxcook.human.bc import load_bc
from jaxcook.io.checkpoints import file_digest
from jaxcook.rl.ppo import PartnerSpec, PPOConfig
from jaxcook.rl.runs import RunError, RunResult, train_population


def bc_partners(paths: Sequence[str | Path], layout: str, stuck_time: int = 3) -> tuple[PartnerSpec, object, dict]:
    """``(PartnerSpec, stacked params, partner_info)`` for BC checkpoints trained on ``layout``."""
    if not paths:
        raise RunError("PPO_BC needs at least one BC model")
    loaded = [load_bc(p, layout=canonical_name(layout)) for p in paths]
    nets = {(tuple(m["hidden"]), m.get("activation", "relu"), m["obs"]) for _, _, m in loaded}
    if len(nets) > 1:
        raise RunError(f"BC partners must share one network and observation; got {sorted(nets)}")
    network, _, meta = loaded[0]
    params = jax.tree.map(lambda *x: jnp.stack(x), *[p for _, p, _ in loaded])
    policy = BCPolicy(network, obs=meta["obs"], stuck_time=stuck_time)
    info = {"policy": "bc", "stuck_time": stuck_time,
            "models": [{"path": str(p), "sha256": file_digest(p)}
                       for p in paths]}
    return PartnerSpec(policy=policy, size=len(paths)), params, info


def pool_num_envs(size: int, num_envs: int = PPOConfig.num_envs) -> int:
    """The env count nearest ``num_envs`` (ties upwards, at least ``size``) that splits into ``size`` equal
    groups, as the per-episode schedule needs (each group plays its own partner): ``num_envs`` itself when
    ``size`` divides it (16 envs: 15 for 3 partners, 18 for 6, 32 for 32)."""
    if size < 1 or num_envs < 1:
        raise ValueError(f"pool size and num_envs must be >= 1, got {size} and {num_envs}")
    if num_envs % size == 0:
        return num_envs
    lo = num_envs // size * size
    hi = lo + size
    return lo if lo and num_envs - lo < hi - num_envs else hi


def run_ppo_bc(config: PPOConfig, seeds: Sequence[int], run_dir: str | Path, bc_paths: Sequence[str | Path], *,
               stuck_time: int = 3, chunk_updates: int = 25, log=print) -> RunResult:
    partner, params, info = bc_partners(bc_paths, config.layout, stuck_time)
    if config.num_envs % partner.size and config.partner_schedule == "episode":
        raise RunError(f"num_envs={config.num_envs} must be a multiple of the {partner.size} BC partners")
    return train_population(config, seeds, run_dir, partner=partner, partner_params=params, partner_info=info,
                            chunk_updates=chunk_updates, log=log, title="PPO_BC: PPO with a BC partner",
                            kind="ppo_bc")
