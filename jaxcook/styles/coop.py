"""Cooperative models for the AA agent: for each archetype, the population member closest to it, and a PPO
agent trained against that member; then the AA agent assembled from them.

"Closest" is measured between the archetype and each member's mean feature vector over its play-data rows,
in the units the archetypes were fitted in (the data divided by their overall RMS, which keeps the geometry).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.aa_agent import AAAgent, AAParams
from jaxcook.styles.simplex import simplex_projector


def closest_members(table: dict, features: Sequence[str], archetypes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(member index per archetype [K], distances [K, M]) from the play-data table."""
    x = np.stack([table[f] for f in features], 1).astype(np.float64)
    members = np.unique(table["member"])
    means = np.stack([x[table["member"] == m].mean(0) for m in members])  # [M, d]
    rms = np.sqrt(np.mean((x - x.mean(0)) ** 2)) or 1.0
    dist = np.linalg.norm((np.asarray(archetypes)[:, None, :] - means[None]) / rms, axis=-1)  # [K, M]
    return members[np.argmin(dist, axis=1)], dist


def load_archetypes(path: str | Path) -> dict:
    """The ``archetypes.json`` written by ``cluster/archetypes.py``."""
    d = json.loads(Path(path).read_text())
    for key in ("features", "archetypes"):
        if key not in d:
            raise ValueError(f"{path}: not an archetypes file (no {key!r})")
    d["archetypes"] = np.asarray(d["archetypes"], np.float64)
    return d


def make_aa_agent(network, obs: str, model_params: Sequence, archetypes: np.ndarray, rule: str = "sample",
                  horizon: int = 400, **options) -> tuple[AAAgent, AAParams]:
    """The AA agent and its params from K cooperative models (one network) and the K archetypes."""
    archetypes = np.asarray(archetypes, np.float64)
    if len(model_params) != archetypes.shape[0]:
        raise ValueError(f"{len(model_params)} cooperative models for {archetypes.shape[0]} archetypes")
    if archetypes.shape[1] != 4:
        raise ValueError(f"the AA agent reads the study's 4 features; archetypes have {archetypes.shape[1]}")
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *model_params)
    agent = AAAgent(network=network, obs=obs, num_models=len(model_params), rule=rule, horizon=horizon, **options)
    return agent, AAParams(models=stacked, projector=simplex_projector(archetypes, dtype=np.float32))
