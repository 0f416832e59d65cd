"""AI partners for the play server: any agent source (:mod:`jaxcook.sources`, the one grammar the study file uses
too), loaded as a :class:`Partner`.

:func:`load_partner` takes what an operator types after ``--partner`` (never what a client sends) and returns
a :class:`Partner`: the policy (a static, hashable description), its params, the env it was trained in (its
layout, rules, cook time and horizon: :class:`~jaxcook.env.EnvSpec`) and a one-line description for the page.
The specs accepted are :class:`jaxcook.sources.AgentSource`'s: ``random``, ``scripted[:EPS]``,
``zoo:KIND/LAYOUT``, a run, an FCP run, one checkpoint, a BC model directory, an AA agent's ``coop.json``.

A spec that cannot be used raises :class:`PartnerError` naming the spec and the problem.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from jaxcook.agents.policy import BCPolicy, NetworkPolicy, RandomPolicy
from jaxcook.archetypes.agent import DEFAULT_RULE, AAAgent
from jaxcook.env import EnvSpec
from jaxcook.sources import HUMAN, AgentSource, SourceError
from jaxcook.zoo import PREFIX as ZOO_PREFIX
from jaxcook.zoo import list_agents as zoo_agents

__all__ = ["BATCH_PARAMS_FREE", "HUMAN", "Partner", "PartnerError", "default_partners", "load_partner"]

#: policies whose ``act`` ignores ``env_params``; any other policy is called once per game (vmapped), so it
#: sees each game's own (padded) layout params
BATCH_PARAMS_FREE = (NetworkPolicy, BCPolicy, RandomPolicy, AAAgent)


class PartnerError(ValueError):
    """A partner spec that cannot be loaded; the message names the spec and the problem."""


@dataclasses.dataclass(frozen=True)
class Partner:
    """A policy that can take a seat: ``policy.act(params, obs, state, seat, carry, key, env_params)``."""

    name: str
    kind: str  # "random", "scripted", "ppo", "bc", "aa"
    policy: Any  # hashable: the compiled tick is shared by every server with the same policies
    params: Any = dataclasses.field(compare=False, hash=False, repr=False)
    layout: str | None = None  # the layout it was trained on (None: it plays any)
    description: str = ""
    source: str = ""  # the operator's spec (shown to the admin, never to players)
    env: EnvSpec | None = None  # what it was trained in (None: it plays any game)

    @property
    def obs(self) -> str | None:
        return self.policy.obs

    @property
    def per_game_params(self) -> bool:
        """Whether its ``act`` reads ``env_params`` (the scripted cook): then it is vmapped over games."""
        return not isinstance(self.policy, BATCH_PARAMS_FREE)

    def mismatch(self, rules: str, cook_time: int, steps: int) -> str | None:
        """Why this partner cannot play a game of these rules, cook time and length (None: it can): another rule
        set or cook time than it was trained with, or, for an observation that reads the horizon, another length."""
        if self.env is None:
            return None
        game = EnvSpec(self.env.layout, rules, steps, cook_time, self.env.obs)
        fields = ("rules", "cook_time") + (("horizon",) if self.env.reads_horizon else ())
        diff = self.env.differences(game, fields)
        if not diff:
            return None
        said = "; ".join(d.replace(" vs ", ", the game has ") for d in diff)
        return f"partner {self.name!r} was trained with {said} (set the game's rules, cook_time and steps to its own)"

    def public(self) -> dict:
        """What the page may know: name, kind, description, layout."""
        return {"name": self.name, "kind": self.kind, "description": self.description, "layout": self.layout}


def default_partners() -> list[str]:
    """What the play server offers when no ``--partner`` is given: the zoo's FCP agent of every layout it holds,
    then the scripted cook and random."""
    return [f"{ZOO_PREFIX}{n}" for n in zoo_agents() if n.startswith("fcp/")] + ["scripted", "random"]


def load_partner(spec: str, name: str | None = None, aa_rule: str = DEFAULT_RULE) -> Partner:
    """A :class:`Partner` from an operator's spec (see :mod:`jaxcook.sources`); ``name`` defaults to a short
    name derived from the spec."""
    try:
        source = AgentSource.parse(spec)
        if source.kind == HUMAN:
            raise SourceError("'human' is a seat for a person, not a partner to load")
        agent = source.load(aa_rule)
    except SourceError as e:
        what = spec if isinstance(spec, str) and spec else None
        msg = str(e).removeprefix(f"{what}: ")  # the source's own message may start with the spec: said once
        raise PartnerError(f"--partner {what}: {msg}" if what else msg) from None
    return Partner(name or _default_name(source, agent), agent.kind, agent.policy, agent.params, agent.layout,
                   agent.description, spec, agent.env)


def _default_name(source: AgentSource, agent) -> str:
    if source.kind == "zoo":  # KIND_LAYOUT, the layout in its canonical name
        return f"{source.spec[len(ZOO_PREFIX):].partition('/')[0]}_{agent.layout}"
    if source.kind in ("random", "scripted"):
        return source.kind
    path = Path(source.spec)
    if source.path is not None and source.path.is_dir():
        return path.name
    return path.parent.name if path.name in ("coop.json", "model.ckpt") else path.stem or path.name
