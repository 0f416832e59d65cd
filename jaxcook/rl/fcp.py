"""Fictitious co-play (Strouse et al. 2021) on jaxcook: a self-play population, then one agent against it.

Stage 1 trains ``seeds`` self-play agents together and keeps ``len(checkpoint_fractions)`` checkpoints of
each (the partner population: 5 x 4 = 20 by default). Stage 2 trains the FCP agent against the frozen
population (a uniformly drawn partner and seat per episode). Both stages are resumable runs
(:mod:`jaxcook.rl.runs`); a finished stage 1 is reused as it is. :func:`evaluate_with_population` and
:func:`fcp_report` give what the researcher reads first.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.play import cross_play
from jaxcook.rl.distributed import is_lead
from jaxcook.rl.ppo import PartnerSpec, PPOConfig
from jaxcook.rl.reports import checkpoint_labels, evaluation_table, markdown_table, where_curve
from jaxcook.rl.runs import RunResult, duration, train_population


def stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def population_params(result: RunResult):
    """The kept checkpoints of a stage-1 run, stacked in (seed, checkpoint) order, and their keys."""
    keys = sorted(result.checkpoints)
    return stack([result.checkpoints[k] for k in keys]), keys


def best_member(stage1: RunResult) -> tuple[int, int]:
    """The (seed, checkpoint) of the population's best self-play evaluation among the final checkpoints (ties: the
    lowest seed)."""
    last = max(k for _, k in stage1.checkpoints)
    finals = sorted((s, k) for s, k in stage1.checkpoints if k == last)
    return max(finals, key=lambda sk: (stage1.evaluations.get(sk, float("-inf")), -sk[0]))


def run_fcp(sp_config: PPOConfig, fcp_config: PPOConfig, seeds: int, run_dir: str | Path, *, fcp_seed: int = 0,
            chunk_updates: int = 25, log=print, max_updates: int | None = None,
            eval_games: int = 32, warm_start: bool = False) -> tuple[RunResult, RunResult | None]:
    """Both stages; with ``max_updates`` (updates in this call, over both stages) stage 2 is ``None`` when the
    budget ends first (the runs are saved: the same call continues them). ``warm_start``: the FCP agent starts
    from the population's best final checkpoint (:func:`best_member`; its optimiser afresh) instead of a fresh
    init, for layouts where a learner from scratch seldom finds the first delivery among weak partners (the
    checkpoint is part of stage 2's identity: a resume with another start is refused)."""
    run_dir = Path(run_dir)
    log = log if is_lead() else (lambda _: None)
    log(f"== stage 1: {seeds} self-play seeds x {len(sp_config.checkpoint_fractions)} checkpoints -> {run_dir}/stage1")
    stage1 = train_population(sp_config, range(seeds), run_dir / "stage1", chunk_updates=chunk_updates,
                              allow_finished=True, log=log, title="FCP stage 1: self-play population",
                              max_updates=max_updates, eval_games=eval_games)
    left = None if max_updates is None else max_updates - stage1.session_updates
    if not stage1.finished or left == 0:
        return stage1, None
    pop, keys = population_params(stage1)
    log(f"== stage 2: the FCP agent against {len(keys)} frozen partners -> {run_dir}/stage2")
    partner = PartnerSpec.of_network(stage1.network, sp_config.obs, len(keys))
    init = {}
    if warm_start:
        seed, k = best_member(stage1)
        path = stage1.checkpoint_paths[(seed, k)]
        log(f"stage 2 starts from {path.name} (self-play {stage1.evaluations.get((seed, k), float('nan')):.1f})")
        init = {"init_params": jax.tree.map(lambda x: jnp.asarray(x)[None], stage1.checkpoints[(seed, k)]),
                "init_info": {"path": path.name, "seed": seed, "checkpoint": k}}
    stage2 = train_population(fcp_config, [fcp_seed], run_dir / "stage2", partner=partner, partner_params=pop,
                              chunk_updates=chunk_updates, allow_finished=True, log=log,
                              title="FCP stage 2: agent vs population", kind="fcp", max_updates=left,
                              eval_games=eval_games, **init)
    return stage1, stage2


def fcp_stage2_config(sp_config: PPOConfig, population_size: int, **overrides) -> PPOConfig:
    """Stage-2 defaults: envs a multiple of the population size, the same network and observation."""
    envs = overrides.pop("num_envs", None) or population_size * max(1, round(sp_config.num_envs / population_size))
    return dataclasses.replace(sp_config, num_envs=envs, **overrides).validate(self_play=False)


def evaluate_with_population(stage1: RunResult, stage2: RunResult, games: int, seed: int = 2024) -> np.ndarray:
    """float32 [P, 2, games]: the FCP agent's sparse return with each kept checkpoint of the population (in
    (seed, checkpoint) order), the agent in seat 0, then in seat 1. Runs on this process's devices only."""
    cfg = stage1.config
    pop, _ = population_params(stage1)
    agent = jax.tree.map(lambda x: jnp.asarray(x)[:1], stage2.params)  # the one FCP seed, as a population of 1
    env, env_params = cfg.env_spec.env(), cfg.env_spec.params()
    play = jax.jit(lambda a, p, k: cross_play(env, env_params, stage1.network, a, p, k, games, cfg.horizon))
    return np.asarray(play(agent, pop, jax.random.PRNGKey(seed)))[0]


def fcp_report(stage1: RunResult, stage2: RunResult, with_population: np.ndarray, eval_seconds: float,
               run_dir: str | Path) -> list[str]:
    """The end of ``train/fcp.py``: the population's self-play evaluation (seed x checkpoint), the FCP agent with
    each partner, each stage's wall time, where the curves and checkpoints are."""
    run_dir = Path(run_dir)
    sp, fc = stage1.config, stage2.config
    labels = checkpoint_labels(sp)
    keys = sorted(stage1.checkpoints)
    by_key = {k: with_population[i] for i, k in enumerate(keys)}
    rows = [(seed, [float(by_key[(seed, j)].mean()) if (seed, j) in by_key else None for j in range(len(labels))])
            for seed in stage1.seeds]
    games = with_population.shape[-1]
    mix = (f"; the chance that the partner is the agent itself falls from 1 to 0 over env steps "
           f"{fc.self_play_mix[0]:,}-{fc.self_play_mix[1]:,}" if fc.self_play_mix[1] > 0 else "")
    final = float(stage2.metrics["episode_return"][0, -1])
    layout = sp.layout if "\n" not in sp.layout else "a custom layout"
    return [
        f"== FCP on {layout}: {run_dir}",
        f"Stage 1, the population: {len(stage1.seeds)} self-play seeds x {len(labels)} kept checkpoints, "
        f"{sp.num_updates * sp.steps_per_update:,} env steps per seed; {duration(stage1.wall_seconds)} of training",
        f"Self-play evaluation of each kept checkpoint (mean sparse return per {sp.horizon}-step game, "
        f"{stage1.eval_games} games, sampled actions):",
        *evaluation_table(stage1),
        "",
        f"Stage 2, the FCP agent: {fc.num_updates * fc.steps_per_update:,} env steps against the {len(keys)} "
        f"partners{mix}; {duration(stage2.wall_seconds)} of training",
        f"The FCP agent with each partner of the population (mean sparse return per game, {games} games in each "
        "seat, sampled actions):",
        *markdown_table("partner seed", labels, rows, mean_row=True),
        f"With the whole population: {with_population.mean():.1f} (agent in seat 0: "
        f"{with_population[:, 0].mean():.1f}, seat 1: {with_population[:, 1].mean():.1f}); its last training "
        f"return: {final:.1f}",
        "",
        f"Wall time: stage 1 {duration(stage1.wall_seconds)}, stage 2 {duration(stage2.wall_seconds)} (training, "
        f"all sessions, compile included), this evaluation {duration(eval_seconds)}",
        f"Curves: {where_curve(run_dir / 'stage1')}; {where_curve(run_dir / 'stage2')}",
        f"Checkpoints: {len(stage1.checkpoint_paths)} in {run_dir / 'stage1' / 'population'}; the FCP agent: "
        + ", ".join(str(p) for _, p in sorted(stage2.checkpoint_paths.items())),
        f"Held-out partners and cross-play: docs/trainer.md (eval/crossplay.py); this report: {run_dir / 'report.md'}",
    ]
