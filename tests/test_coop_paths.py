"""A ``coop.json`` names its models relative to the project ``train/coop.py`` ran in: wherever a server, a study
or an evaluation starts, the models loaded are those of the ``coop.json``'s own project, a missing one is named
with where it was looked for, and a ``coop.json`` with absolute paths loads as written."""

from __future__ import annotations

import json
import shutil

import jax
import jax.numpy as jnp
import pytest

from jaxcook.agents.networks import make_network
from jaxcook.archetypes.coop import coop_model_paths, read_coop
from jaxcook.env.spec import EnvSpec
from jaxcook.io.checkpoints import save_checkpoint
from jaxcook.sources import AgentSource, SourceError
from jaxcook.web.partners import PartnerError, load_partner

OBS = "featurized96"
ARCHETYPES = [[6.0, 2.0, 1.0, 3.0], [1.0, 6.0, 4.0, 1.0]]


def _models(root, hidden: int) -> list[str]:
    """Two untrained cooperative models of width ``hidden`` under ``root``, named as train/coop.py names them."""
    spec = EnvSpec("cramped_room", obs=OBS)
    dim = int(spec.env().reset(jax.random.PRNGKey(0), spec.params())[0].shape[-1])
    net = make_network("mlp", hidden=(hidden, hidden))
    names = []
    for k in range(2):
        rel = f"runs/coop_cramped_room/archetype{k}/population/seed0_ckpt3.ckpt"
        params = net.init(jax.random.PRNGKey(k), jnp.zeros((1, dim), jnp.float32))
        save_checkpoint(root / rel, params, {"kind": "coop", "layout": "cramped_room", "rules": "2019", "obs": OBS,
                                            "network": "mlp", "hidden": [hidden, hidden],
                                            "config": {"horizon": 400}, "env_steps": 0})
        names.append(rel)
    return names


def test_a_coop_json_loads_its_own_projects_models_from_anywhere(tmp_path, monkeypatch):
    project, elsewhere = tmp_path / "project", tmp_path / "elsewhere"
    rel = _models(project, hidden=16)
    coop = project / "runs/coop_cramped_room/coop.json"
    coop.write_text(json.dumps({"archetypes": ARCHETYPES, "models": [{"model": m} for m in rel]}))
    _models(elsewhere, hidden=8)  # the same relative names in the directory the server starts in: not these
    monkeypatch.chdir(elsewhere)
    assert coop_model_paths(coop) == [project / m for m in rel]
    for spec in (str(coop), str(coop.parent)):
        p = load_partner(spec)
        widths = {x.shape[-1] for x in jax.tree.leaves(p.params) if x.ndim == 3}  # [models, in, out] kernels
        assert p.kind == "aa" and 16 in widths and 8 not in widths  # the project's models, not the cwd's
        assert AgentSource.parse(spec).kind == "aa"  # the study file's probe finds them too
    assert read_coop(coop)["layout"] == "cramped_room"
    # the models of the working directory only where the coop.json's project has none (a coop.json moved away)
    moved = tmp_path / "moved.json"
    shutil.copy(coop, moved)
    assert coop_model_paths(moved) == [elsewhere / m for m in rel]
    # absolute paths load as written
    absolute = tmp_path / "absolute.json"
    absolute.write_text(json.dumps({"archetypes": ARCHETYPES, "models": [{"model": str(project / m)} for m in rel]}))
    assert coop_model_paths(absolute) == [project / m for m in rel]


def test_a_missing_model_is_named_with_where_it_was_looked_for(tmp_path, monkeypatch):
    project = tmp_path / "project"
    rel = _models(project, hidden=16)
    coop = project / "runs/coop_cramped_room/coop.json"
    coop.write_text(json.dumps({"archetypes": ARCHETYPES, "models": [{"model": m} for m in rel]}))
    (project / rel[1]).unlink()
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SourceError, match=r"coop.json: models\[1\].model '.*archetype1.*' is not a file under "
                                          r".*coop_cramped_room or any directory above it, nor under the working"):
        AgentSource.parse(str(coop))
    with pytest.raises(PartnerError, match="archetype1"):
        load_partner(str(coop))
