"""What a finished (or stopped) run reports: the kept checkpoints' evaluations as markdown tables, the training time,
where the curve and checkpoints are. Plain text from a :class:`~jaxcook.rl.runs.RunResult`; the training scripts
print it (process 0 only), :mod:`jaxcook.rl.fcp` builds its report from the same pieces."""

from __future__ import annotations

import numpy as np

from jaxcook.agents.rundir import RunDir
from jaxcook.rl.distributed import is_lead
from jaxcook.rl.ppo import PPOConfig
from jaxcook.rl.runs import duration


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
    run = RunDir(run_dir)
    if run.curve_file.exists():
        return str(run.curve_file)
    return f"none drawn (pip install 'jaxcook[viz]'); the numbers are in {run.metrics_file}"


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
            f"Checkpoints: {len(result.checkpoint_paths)} in {RunDir(run_dir).population}"]


def print_summary(result, run_dir, what: str = "") -> None:
    """:func:`run_report`, printed by process 0 only."""
    if is_lead():
        print("\n".join(run_report(result, run_dir, what)))
