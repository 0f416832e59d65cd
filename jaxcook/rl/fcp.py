"""Fictitious co-play (Strouse et al. 2021) on jaxcook: a self-play population, then one agent against it.

Stage 1 trains ``seeds`` self-play agents together and keeps ``len(checkpoint_fractions)`` checkpoints of
each (the partner population: 5 x 4 = 20 by default). Stage 2 trains the FCP agent against the frozen
population (a uniformly drawn partner and seat per episode). Both stages are resumable runs
(:mod:`jaxcook.rl.runs`); a finished stage 1 is reused as it is.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp

from jaxcook.rl.ppo import PartnerSpec, PPOConfig
from jaxcook.rl.runs import RunResult, train_population


def stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def population_params(result: RunResult):
    """The kept checkpoints of a stage-1 run, stacked in (seed, checkpoint) order, and their keys."""
    keys = sorted(result.checkpoints)
    return stack([result.checkpoints[k] for k in keys]), keys


def run_fcp(sp_config: PPOConfig, fcp_config: PPOConfig, seeds: int, run_dir: str | Path, *, fcp_seed: int = 0,
            chunk_updates: int = 10, log=print) -> tuple[RunResult, RunResult]:
    run_dir = Path(run_dir)
    log(f"== stage 1: {seeds} self-play seeds x {len(sp_config.checkpoint_fractions)} checkpoints -> {run_dir}/stage1")
    stage1 = train_population(sp_config, range(seeds), run_dir / "stage1", chunk_updates=chunk_updates,
                              allow_finished=True, log=log, title="FCP stage 1: self-play population")
    pop, keys = population_params(stage1)
    log(f"== stage 2: the FCP agent against {len(keys)} frozen partners -> {run_dir}/stage2")
    partner = PartnerSpec.of_network(stage1.network, sp_config.obs, len(keys))
    stage2 = train_population(fcp_config, [fcp_seed], run_dir / "stage2", partner=partner, partner_params=pop,
                              chunk_updates=chunk_updates, allow_finished=True, log=log,
                              title="FCP stage 2: agent vs population", kind="fcp")
    return stage1, stage2


def fcp_stage2_config(sp_config: PPOConfig, population_size: int, **overrides) -> PPOConfig:
    """Stage-2 defaults: envs a multiple of the population size, the same network and observation."""
    envs = overrides.pop("num_envs", None) or population_size * max(1, round(sp_config.num_envs / population_size))
    return dataclasses.replace(sp_config, num_envs=envs, **overrides).validate(self_play=False)
