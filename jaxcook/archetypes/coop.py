"""Cooperative models for the AA agent: for each archetype, the population member closest to it, and a PPO
agent trained against that member; then the AA agent assembled from them.

"Closest" is measured between the archetype and each member's mean feature vector over its play-data rows,
in the units the archetypes were fitted in (the data divided by their overall RMS, which keeps the geometry).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.agents.loading import checkpoint_paths, load_policies
from jaxcook.archetypes.agent import AAAgent, AAParams
from jaxcook.io.checkpoints import read_metadata
from jaxcook.io.tables import load_table
from jaxcook.rl.ppo import PartnerSpec
from jaxcook.rl.runs import train_population
from jaxcook.solvers.simplex import simplex_projector


def closest_members(table: dict, features: Sequence[str], archetypes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(member index per archetype [K], distances [K, M]) from the play-data table."""
    x = np.stack([table[f] for f in features], 1).astype(np.float64)
    members = np.unique(table["member"])
    means = np.stack([x[table["member"] == m].mean(0) for m in members])  # [M, d]
    rms = np.sqrt(np.mean((x - x.mean(0)) ** 2)) or 1.0
    dist = np.linalg.norm((np.asarray(archetypes)[:, None, :] - means[None]) / rms, axis=-1)  # [K, M]
    return members[np.argmin(dist, axis=1)], dist


def _read_json(path: str | Path, what: str, keys: Sequence[str]) -> dict:
    try:
        d = json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not {what} (not JSON: {e})") from None
    for key in keys:
        if not isinstance(d, dict) or key not in d:
            raise ValueError(f"{path}: not {what} (no {key!r})")
    return d


def load_archetypes(path: str | Path) -> dict:
    """The ``archetypes.json`` written by ``cluster/archetypes.py``."""
    d = _read_json(path, "an archetypes file from cluster/archetypes.py", ("features", "archetypes"))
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


def train_coop_models(population_dir: str | Path, archetypes_path: str | Path, playdata_path: str | Path, config,
                      run_dir: str | Path, seed: int = 0, chunk_updates: int = 25, log=print) -> dict:
    """For each archetype: the closest population member, and a PPO agent trained against it (one resumable
    run each, ``<run_dir>/archetype{k}``). Writes and returns ``<run_dir>/coop.json``."""

    arch = load_archetypes(archetypes_path)
    table, meta = load_table(playdata_path)
    paths = checkpoint_paths([population_dir])
    names, stacked, net, pmeta = load_policies(paths)
    if pmeta["layout"] != config.layout:
        raise ValueError(f"the population was trained on {pmeta['layout']}, the config says {config.layout}")
    if meta.get("members") and list(meta["members"]) != list(names):
        raise ValueError(f"{playdata_path} was recorded with other members than {population_dir}")
    members, dist = closest_members(table, arch["features"], arch["archetypes"])
    run_dir = Path(run_dir)
    out = {"archetypes": arch["archetypes"].tolist(), "features": arch["features"], "population": str(population_dir),
           "playdata": str(playdata_path), "models": []}
    for k, m in enumerate(members):
        m = int(m)
        log(f"== archetype {k + 1}/{len(members)}: partner {names[m]} (distance {dist[k, m]:.2f})")
        partner = PartnerSpec.of_network(net, pmeta["obs"], 1)
        params = jax.tree.map(lambda x, m=m: x[m:m + 1], stacked)
        res = train_population(config, [seed], run_dir / f"archetype{k}", partner=partner, partner_params=params,
                               partner_info={"member": names[m], "path": str(paths[m]), "archetype": k},
                               chunk_updates=chunk_updates, allow_finished=True, log=log,
                               title=f"cooperative model for archetype {k + 1}", kind="coop")
        final = max(res.checkpoint_paths, key=lambda key: key[1])
        out["models"].append({"archetype": k, "partner": names[m], "partner_path": str(paths[m]),
                              "run_dir": str(run_dir / f"archetype{k}"), "model": str(res.checkpoint_paths[final]),
                              "final_return_with_partner": float(res.metrics["episode_return"][0, -1])})
    (run_dir / "coop.json").write_text(json.dumps(out, indent=1))
    return out


def load_aa_agent(coop_json: str | Path, rule: str = "sample", **options):
    """``(AAAgent, AAParams)`` from the ``coop.json`` of :func:`train_coop_models`."""
    d = _read_json(coop_json, "a coop.json from train/coop.py", ("models", "archetypes"))
    names, stacked, net, meta = load_policies([Path(m["model"]) for m in d["models"]])
    models = [jax.tree.map(lambda x, i=i: x[i], stacked) for i in range(len(names))]
    return make_aa_agent(net, meta["obs"], models, np.asarray(d["archetypes"]), rule=rule,
                         horizon=int(meta["config"]["horizon"]), **options)


def read_coop(coop_json: str | Path) -> dict:
    """What a ``coop.json`` says of its AA agent without loading a network: ``archetypes`` float64 [K, 4] (the
    study features' units), ``features`` (their names), ``horizon`` (the game length its alignment scales
    to) and ``layout``, from the first cooperative model's checkpoint."""
    d = _read_json(coop_json, "a coop.json from train/coop.py", ("models", "archetypes"))
    if not d["models"]:
        raise ValueError(f"{coop_json}: no cooperative models")
    meta = read_metadata(Path(d["models"][0]["model"]))
    return {"archetypes": np.asarray(d["archetypes"], np.float64), "features": d.get("features"),
            "horizon": int(meta["config"]["horizon"]), "layout": meta.get("layout")}
