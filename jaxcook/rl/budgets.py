"""Training budgets per layout: the env steps (and shaped-reward horizon) a layout needs beyond the trainer's
defaults, used by ``train/selfplay.py`` and ``train/ppo_bc.py`` when the command names no budget.

The trainer's defaults (``PPOConfig``: 500k env steps, the shaped reward over those 500k) were swept on
cramped_room only. On the 2019 comparison's other layouts, runs with today's defaults were measured
(docs/human_data.md): asymmetric_advantages and coordination_ring reach the self-play returns of the earlier,
longer runs within 500k, forced_coordination and counter_circuit do not, so they train longer here, with the
shaped reward scheduled over the whole run as the default does.
"""

from __future__ import annotations

from jaxcook.env.layouts import LAYOUT_ALIASES
from jaxcook.rl.ppo import PPOConfig

BUDGET_FIELDS = ("total_env_steps", "shaping_horizon")

# layout -> the budget fields that differ from PPOConfig's defaults (measured: docs/human_data.md)
LAYOUT_BUDGETS: dict[str, dict[str, int]] = {
    "forced_coordination": {"total_env_steps": 1_500_000, "shaping_horizon": 1_500_000},
}


def layout_budget(layout: str) -> dict[str, int]:
    """``{"total_env_steps", "shaping_horizon"}`` for ``layout`` (either naming scheme): its entry in
    :data:`LAYOUT_BUDGETS`, else the trainer's defaults (grid text included)."""
    out = {f: getattr(PPOConfig, f) for f in BUDGET_FIELDS}
    out.update(LAYOUT_BUDGETS.get(LAYOUT_ALIASES.get(layout, layout), {}))
    return out
