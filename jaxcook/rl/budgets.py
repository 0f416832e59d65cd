"""Training budgets per layout: the env steps, shaped-reward horizon (and entropy bonus) a layout needs beyond the
trainer's defaults, used by ``train/selfplay.py`` and ``train/ppo_bc.py`` when the command names no budget.

The trainer's defaults (``PPOConfig``: 500k env steps, the shaped reward over those 500k) were swept on
cramped_room only. Self-play with them on the 2019 comparison's other layouts (3 seeds, 2026-12-23; final
self-play evaluation, mean over seeds, beside the earlier defaults' longer runs of docs/human_data.md):
asymmetric_advantages 406.5 (480 / 260 / 479; earlier 453.0 at 5M), coordination_ring 239.8 (earlier 239.5 at
3M): no entry; forced_coordination 113.5 at 500k (earlier 229.2 at 3M) but 260.0 at 1.5M with the shaped reward
over the run: the entry below. counter_circuit: 0.0 on all 3 seeds at 500k (earlier 100.0 at 4M, entropy 0.02).
Its seeds that fail pot onions, pick up soups and drop them on a counter for the shaped rewards and never find
the serving window (2M env steps, the shaped reward over the run, entropy 0.01: 2 of 3 seeds at 0 after 960k);
entropy 0.03 finds it sooner and on more seeds (2026-12-23; docs/ecosystem.md, "counter_circuit's budget"): its entry.
"""

from __future__ import annotations

from jaxcook.env.layouts import LAYOUT_ALIASES
from jaxcook.rl.ppo import PPOConfig

BUDGET_FIELDS = ("total_env_steps", "shaping_horizon", "ent_coef")

# layout -> the budget fields that differ from PPOConfig's defaults (measured: docs/human_data.md, docs/ecosystem.md)
LAYOUT_BUDGETS: dict[str, dict[str, float]] = {
    "forced_coordination": {"total_env_steps": 1_500_000, "shaping_horizon": 1_500_000},
    "counter_circuit": {"total_env_steps": 2_000_000, "shaping_horizon": 2_000_000, "ent_coef": 0.03},
}


def layout_budget(layout: str) -> dict[str, float]:
    """``{"total_env_steps", "shaping_horizon", "ent_coef"}`` for ``layout`` (either naming scheme): its entry in
    :data:`LAYOUT_BUDGETS`, else the trainer's defaults (grid text included)."""
    out = {f: getattr(PPOConfig, f) for f in BUDGET_FIELDS}
    out.update(LAYOUT_BUDGETS.get(LAYOUT_ALIASES.get(layout, layout), {}))
    return out
