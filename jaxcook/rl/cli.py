"""Command-line plumbing shared by the training scripts (the scripts themselves stay thin)."""

from __future__ import annotations

import argparse
import dataclasses

from jaxcook.io.cli import positive_int
from jaxcook.rl.budgets import BUDGET_FIELDS, LAYOUT_BUDGETS, layout_budget
from jaxcook.rl.distributed import add_distributed_args
from jaxcook.rl.ppo import PPOConfig, ppo_config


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
