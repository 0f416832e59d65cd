"""How the zoo is trained: the commands (the project's own training scripts) and their budgets, per layout.

The budgets: cramped_room takes the trainer's defaults (500k env steps per self-play seed, 5 seeds, the FCP
stage 2's 3M; swept on that layout, docs/trainer.md). The four other layouts were never swept with the current
defaults; their 2019 comparison (docs/human_data.md) needed 3-5M env steps with the older, slower-learning
defaults. The machine the zoo was trained on ran at ~6k env-steps/s (two cores shared with other jobs), so they
take 1M per self-play seed (1.5M on counter_circuit, whose long trips make it the slowest to learn), 3 seeds for
the FCP population (12 partners), a 1.5M stage 2 and a 1M PPO_BC (1.5M on counter_circuit): 5.5-7.5M env steps
a layout. The cards carry the scores the agents reach at these budgets, whatever they are.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from jaxcook.env.layouts import CLASSIC_LAYOUTS, canonical_name

#: the kinds of agent the zoo holds, and what each is
KINDS = {
    "sp": "self-play PPO (seed 0 of the FCP population, its final checkpoint)",
    "fcp": "fictitious co-play agent (trained against the frozen self-play population)",
    "ppo_bc": "PPO trained with the BC_train model as partner (self-play warm-up)",
    "bc_train": "behaviour-cloned human model, 2019 train split (the PPO_BC partner)",
    "h_proxy": "behaviour-cloned human model, 2019 test split (the human proxy H_proxy)",
}


@dataclasses.dataclass(frozen=True)
class LayoutRecipe:
    layout: str
    sp_seeds: int
    sp_env_steps: int
    fcp_env_steps: int
    fcp_envs: int  # a multiple of the population (sp_seeds x 4 checkpoints)
    ppo_bc_env_steps: int
    # PPO flags beyond the steps, the layout's own (jaxcook.rl.budgets.LAYOUT_BUDGETS; the zoo sits below rl, so
    # they are repeated here, explicit in every command and card, and the suite checks they agree)
    extra_flags: tuple[str, ...] = ()
    fcp_flags: tuple[str, ...] = ()  # train/fcp.py's own, beyond extra_flags


RECIPES: dict[str, LayoutRecipe] = {
    "cramped_room": LayoutRecipe("cramped_room", 5, 500_000, 3_000_000, 40, 500_000),
    "asymmetric_advantages": LayoutRecipe("asymmetric_advantages", 3, 1_000_000, 1_500_000, 36, 1_000_000),
    "coordination_ring": LayoutRecipe("coordination_ring", 3, 1_000_000, 1_500_000, 36, 1_000_000),
    "forced_coordination": LayoutRecipe("forced_coordination", 3, 1_500_000, 1_500_000, 36, 1_500_000),
    "counter_circuit": LayoutRecipe("counter_circuit", 3, 2_000_000, 1_500_000, 36, 2_000_000,
                                    ("--ent-coef", "0.03"), ("--fcp-warm-start",)),
}
assert set(RECIPES) == {canonical_name(x) for x in CLASSIC_LAYOUTS}


def bc_command(runs: Path) -> list[str]:
    return ["train/bc.py", "--out", str(runs / "bc")]


def fcp_command(r: LayoutRecipe, runs: Path) -> list[str]:
    return ["train/fcp.py", "--layout", r.layout, "--seeds", str(r.sp_seeds), "--total-env-steps", str(r.sp_env_steps),
            "--shaping-horizon", str(r.sp_env_steps), *r.extra_flags, *r.fcp_flags,
            "--fcp-env-steps", str(r.fcp_env_steps), "--fcp-envs", str(r.fcp_envs),
            "--run-dir", str(runs / r.layout / "fcp")]


def ppo_bc_command(r: LayoutRecipe, runs: Path) -> list[str]:
    return ["train/ppo_bc.py", "--layout", r.layout, "--seeds", "1", "--total-env-steps", str(r.ppo_bc_env_steps),
            "--shaping-horizon", str(r.ppo_bc_env_steps), *r.extra_flags, "--bc-root", str(runs / "bc"),
            "--run-dir", str(runs / r.layout / "ppo_bc")]


def training_commands(runs: str | Path, layouts=None) -> list[list[str]]:
    """Every training command of the zoo, in order (BC first: PPO_BC needs BC_train), as ``argv`` lists for
    ``python``. Each is resumable, so running them all again trains only what is missing."""
    runs = Path(runs)
    layouts = [canonical_name(x) for x in (layouts or RECIPES)]
    out = [bc_command(runs)]
    for lay in layouts:
        out += [fcp_command(RECIPES[lay], runs), ppo_bc_command(RECIPES[lay], runs)]
    return out


def shell(cmd: list[str]) -> str:
    return " ".join(["python", *cmd])


def python() -> str:
    return sys.executable
