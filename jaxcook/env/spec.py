"""The env spec: everything an agent was trained in (layout, rule set, horizon, cook time, observation), in one
frozen, validated, JSON-able value, and the one place env and params are built from it.

Every checkpoint and run directory stores it whole (``metadata["env"]``, ``run.json["env"]``); every consumer
(cross-play, play data, style features, the play server, the studies, the zoo) builds its env and params from the
spec it loads, so an agent trained with ``--horizon 200 --cook-time 5`` is evaluated and served at 200/5, or
refused with a line saying what differs.

    spec = EnvSpec("cramped_room", horizon=200, cook_time=5, obs="featurized96")
    env, params = spec.env(), spec.params()
    spec == EnvSpec.from_metadata(read_metadata(path))       # what a checkpoint records (older ones: derived)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from jaxcook.env.env import OBSERVATIONS, Overcooked, make_params
from jaxcook.env.layouts import Layout, LayoutError, canonical_name
from jaxcook.env.types import MAX_COOK_TIME, EnvParams

_RULE_SETS = ("2019", "interact")
#: observations that read the horizon (lossless26's urgency plane: fewer than 40 steps left)
HORIZON_OBSERVATIONS = frozenset({"lossless26"})


class EnvSpecError(ValueError):
    """An env spec that is invalid, or differs from the one a consumer needs."""


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """What an agent plays in. ``layout``: a classic name (either naming scheme; stored canonical) or grid text;
    ``obs``: one of :data:`~jaxcook.env.OBSERVATIONS` (None: an agent that reads the state, e.g. scripted)."""

    layout: str = "cramped_room"
    rules: str = "2019"
    horizon: int = 400
    cook_time: int = 20
    obs: str | None = "featurized96"

    def __post_init__(self):
        if not isinstance(self.layout, str) or not self.layout:
            raise EnvSpecError(f"an env spec's layout is a layout name or grid text, got {self.layout!r}")
        try:
            object.__setattr__(self, "layout", canonical_name(self.layout))
        except LayoutError as e:
            if "\n" not in self.layout:  # not grid text either
                raise EnvSpecError(str(e)) from None
        if self.rules not in _RULE_SETS:
            raise EnvSpecError(f"unknown rule set {self.rules!r}; use one of {list(_RULE_SETS)}")
        for name, lo, hi in (("horizon", 1, None), ("cook_time", 1, MAX_COOK_TIME)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
                raise EnvSpecError(f"an env spec's {name} is an integer in {lo}..{hi or 'inf'}, got {v!r}")
        if self.obs is not None and self.obs not in OBSERVATIONS:
            raise EnvSpecError(f"unknown observation {self.obs!r}; choose from {sorted(OBSERVATIONS)}")

    # -- building: the one place env and params come from a spec ------------------------------------------
    def params(self, layout: Layout | None = None) -> EnvParams:
        """The env params of this spec (``layout``: an already built, e.g. padded, layout to use instead of
        building the spec's own)."""
        return make_params(self.layout if layout is None else layout, self.rules, horizon=self.horizon,
                           cook_time=self.cook_time)

    def env(self, **static) -> Overcooked:
        """The env reading this spec's observation (``static``: other :class:`Overcooked` fields)."""
        return Overcooked(obs=self.obs or "lossless26", **static)

    @property
    def reads_horizon(self) -> bool:
        """Whether the observation depends on the horizon (then a game of another length is a mismatch)."""
        return self.obs in HORIZON_OBSERVATIONS

    # -- on disk --------------------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> EnvSpec:
        if not isinstance(d, Mapping):
            raise EnvSpecError(f"an env spec is a table of {[f.name for f in dataclasses.fields(cls)]}, got {d!r}")
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise EnvSpecError(f"unknown env spec field(s) {sorted(unknown)}")
        return cls(**d)

    @classmethod
    def from_metadata(cls, meta: Mapping[str, Any]) -> EnvSpec:
        """The spec a checkpoint's (or run.json's) metadata records: its ``env``, or, for one written before specs
        were stored, derived from what it does record (``layout``, ``rules``, ``obs``, and ``config``'s horizon and
        cook time: a PPO run's; BC models trained on the 2019 data at 400/20)."""
        if "env" in meta:
            return cls.from_dict(meta["env"])
        config = meta.get("config") or {}
        return cls(layout=meta.get("layout", config.get("layout", "cramped_room")),
                   rules=meta.get("rules", config.get("rules", "2019")),
                   horizon=int(config.get("horizon", 400)), cook_time=int(config.get("cook_time", 20)),
                   obs=meta.get("obs", config.get("obs")))

    # -- comparing ------------------------------------------------------------------------------------------
    def differences(self, other: EnvSpec, fields: tuple[str, ...] | None = None) -> list[str]:
        """``["cook_time 5 vs 20", ...]``: the fields (all, or ``fields``) in which the specs differ."""
        names = fields or tuple(f.name for f in dataclasses.fields(self))
        return [f"{n} {getattr(self, n)!r} vs {getattr(other, n)!r}" for n in names
                if getattr(self, n) != getattr(other, n)]

    def require(self, other: EnvSpec, what: str, fields: tuple[str, ...] | None = None) -> None:
        """Raise :class:`EnvSpecError` (one line, naming ``what``) where ``other`` differs from this spec."""
        diff = self.differences(other, fields)
        if diff:
            raise EnvSpecError(f"{what}: env specs differ ({'; '.join(diff)})")
