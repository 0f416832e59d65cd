"""Building frozen config dataclasses from keyword overrides, with errors that name unknown keys."""

from __future__ import annotations

import dataclasses


def build_config(cls, what: str, overrides: dict):
    """``cls(**overrides).validate()``; an unknown key raises ValueError naming it; list values of tuple-typed
    fields (e.g. from JSON or the command line) become tuples, so configs stay hashable."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(overrides) - set(fields)
    if unknown:
        raise ValueError(f"unknown {what} config key(s) {sorted(unknown)}; known: {sorted(fields)}")
    values = {k: tuple(v) if isinstance(fields[k].default, tuple) and isinstance(v, (list, tuple)) else v
              for k, v in overrides.items()}
    return cls(**values).validate()
