"""Command-line plumbing shared by the training scripts (the scripts themselves stay thin)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from jaxcook.io.cli import positive_int
from jaxcook.rl.budgets import BUDGET_FIELDS, LAYOUT_BUDGETS, layout_budget
from jaxcook.rl.distributed import add_distributed_args, is_lead
from jaxcook.rl.ppo import PPOConfig, ppo_config
from jaxcook.rl.runs import duration


def steps_pair(v: str) -> tuple[int, int]:
    """``"START,END"`` env steps (``1e6`` notation allowed) as a pair of ints: the self-play mix flags."""
    return tuple(int(float(x)) for x in v.split(","))


def _tuple_of(t: type):
    """An argparse ``type``: a comma-separated value as a tuple of ``t``."""
    return lambda v: tuple(t(x) for x in v.split(","))


def _field_type(default):
    """The text -> value parser of a PPOConfig field with this default (its ``--flag``'s argparse type)."""
    if isinstance(default, bool):
        return lambda v: v.lower() in ("1", "true", "yes")
    if isinstance(default, tuple):
        return _tuple_of(type(default[0]))
    return type(default)


def config_overrides(pairs) -> dict:
    """``KEY=VALUE`` texts (``hidden=64,64``) as PPOConfig field values, parsed as the field's ``--flag`` is;
    ValueError naming the pair for an unknown key or a value of the wrong type."""
    fields = {f.name: f.default for f in dataclasses.fields(PPOConfig)}
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in fields:
            raise ValueError(f"KEY=VALUE with KEY a PPO config field, got {pair!r}")
        try:
            out[key] = _field_type(fields[key])(value)
        except ValueError:
            raise ValueError(f"{pair!r}: {value!r} is not a {type(fields[key]).__name__}") from None
    return out


def set_flags(pairs) -> dict:
    """The benchmarks' repeatable ``--set KEY=VALUE`` flags as PPOConfig field values (:func:`config_overrides`),
    a bad one refused as a ValueError naming the flag."""
    try:
        return config_overrides(pairs)
    except ValueError as e:
        raise ValueError(f"--set takes {e}") from None


def add_ppo_args(p: argparse.ArgumentParser, warm_up: bool = False, layout_budgets: bool = False) -> None:
    """One ``--flag`` per PPOConfig field, defaults from PPOConfig, plus ``--chunk-updates``.

    ``warm_up`` (scripts that train against partners): ``--self-play-mix`` defaults to the whole run, so the
    learner starts in self-play and meets its partners more and more (resolved by :func:`config_from_args`).
    ``layout_budgets``: ``--total-env-steps`` and ``--shaping-horizon``, when not given, come from the layout's
    budget (:func:`jaxcook.rl.budgets.layout_budget`; the trainer's defaults on most layouts)."""
    for f in dataclasses.fields(PPOConfig):
        flag = "--" + f.name.replace("_", "-")
        default = f.default
        if layout_budgets and f.name in BUDGET_FIELDS:
            longer = ", ".join(f"{lay} {b[f.name]:,}" for lay, b in LAYOUT_BUDGETS.items() if f.name in b)
            p.add_argument(flag, type=_field_type(default), default=None,
                           help=f"(default: the layout's budget: {default:,}" + (f"; {longer}" if longer else "")
                           + ", jaxcook.rl.budgets)")
            continue
        if warm_up and f.name == "self_play_mix":
            p.add_argument(flag, type=steps_pair, default=None,
                           help="START,END env steps over which the chance that an episode's partner is the learner "
                                "itself falls linearly from 1 to 0 (default: 0,TOTAL_ENV_STEPS, the whole run; "
                                "0,0 = the partners only)")
            continue
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        p.add_argument(flag, type=_field_type(default), default=default,
                       help=f"{'comma-separated ' if isinstance(default, tuple) else ''}(default: {shown})")
    p.add_argument("--chunk-updates", type=int, default=25,
                   help="updates per chunk, the run saved after each (the divisor of the run's updates nearest "
                        "below it; default: %(default)s)")


def config_from_args(args: argparse.Namespace, **overrides) -> PPOConfig:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(PPOConfig)}
    values.update(overrides)
    missing = [f for f in BUDGET_FIELDS if values.get(f) is None]  # add_ppo_args(layout_budgets=True), not given
    if missing:
        budget = layout_budget(values.get("layout", PPOConfig.layout))
        values.update({f: budget[f] for f in missing})
    if values.get("self_play_mix") is None:  # add_ppo_args(warm_up=True): self-play warm-up over the whole run
        values["self_play_mix"] = (0, int(values.get("total_env_steps", PPOConfig.total_env_steps)))
    return ppo_config(**values)


def add_run_args(p: argparse.ArgumentParser) -> None:
    """The flags of a resumable run that are not PPO hyperparameters: ``--stop-after-updates`` and the
    multi-process ones (:func:`jaxcook.rl.distributed.add_distributed_args`)."""
    p.add_argument("--stop-after-updates", type=positive_int, default=None, metavar="N",
                   help="train at most N updates in this invocation, then save and stop; the same command "
                        "continues the run (for job time limits)")
    add_distributed_args(p)


def checkpoint_labels(config: PPOConfig) -> list[str]:
    """Each kept checkpoint as the share of the run's updates behind it (``25%`` ...)."""
    return [f"{100 * (u + 1) / config.num_updates:.0f}%" for u in config.checkpoint_updates]


def markdown_table(row_name: str, columns: list[str], rows: list[tuple[object, list]], mean_row: bool) -> list[str]:
    """A markdown table of numbers (None shows as -), with a mean row over the rows when asked."""
    fmt = lambda v: "-" if v is None or not np.isfinite(v) else f"{v:.1f}"
    lines = [f"| {row_name} | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(fmt(v) for v in values) + " |" for name, values in rows]
    if mean_row and len(rows) > 1:
        cols = [[v for _, values in rows if (v := values[c]) is not None] for c in range(len(columns))]
        lines.append("| mean | " + " | ".join(fmt(float(np.mean(c)) if c else None) for c in cols) + " |")
    return lines


def evaluation_table(result) -> list[str]:
    """Seed x kept checkpoint: the evaluation saved with each checkpoint."""
    labels = checkpoint_labels(result.config)
    rows = [(seed, [result.evaluations.get((seed, j)) for j in range(len(labels))]) for seed in result.seeds]
    return markdown_table("seed", labels, rows, mean_row=True)


def where_curve(run_dir) -> str:
    curve = Path(run_dir) / "learning_curve.png"
    if curve.exists():
        return str(curve)
    return f"none drawn (pip install 'jaxcook[viz]'); the numbers are in {Path(run_dir) / 'metrics.ckpt'}"


def run_report(result, run_dir, what: str = "") -> list[str]:
    """What a researcher reads first about a run: where it stands, the evaluation of every kept checkpoint, its
    training time, where the curve and checkpoints are."""
    cfg = result.config
    steps = cfg.num_updates * cfg.steps_per_update
    head = (f"== {what or result.kind}: {run_dir} | {len(result.seeds)} seed(s) x {steps:,} env steps | training "
            f"{duration(result.wall_seconds)} over all sessions (compile included)")
    if not result.finished:
        return [head, f"stopped at update {result.updates_done}/{cfg.num_updates}: the run is saved; run the same "
                      "command to continue"]
    if not result.partner:
        title = (f"Self-play evaluation of each kept checkpoint (mean sparse return per {cfg.horizon}-step game, "
                 f"{result.eval_games} games, sampled actions):")
    else:
        title = "Training return with the partners at each kept checkpoint (mean sparse return per game, that update):"
    final = result.metrics["episode_return"][:, -1]
    return [head, title, *evaluation_table(result),
            f"Final training return per seed: {np.round(final, 1).tolist()} (mean {final.mean():.1f})",
            f"Curve: {where_curve(run_dir)}",
            f"Checkpoints: {len(result.checkpoint_paths)} in {Path(run_dir) / 'population'}"]


def print_summary(result, run_dir, what: str = "") -> None:
    """:func:`run_report`, printed by process 0 only."""
    if is_lead():
        print("\n".join(run_report(result, run_dir, what)))
