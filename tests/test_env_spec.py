"""An agent on disk: its env spec stored whole (checkpoints, run.json), the run directory's names, the one source
grammar; an agent trained at a non-default horizon and cook time is evaluated, recorded and served at them, or
refused with one line."""

from __future__ import annotations

import asyncio
import json
import re

import jax
import pytest
from script_helpers import load_script

from jaxcook import zoo
from jaxcook.agents.loading import checkpoint_paths, load_policies
from jaxcook.agents.rundir import RunDir, checkpoint_name, parse_checkpoint_name
from jaxcook.env import EnvSpec, EnvSpecError
from jaxcook.io.checkpoints import read_metadata
from jaxcook.rl.ppo import ppo_config
from jaxcook.rl.runs import train_population
from jaxcook.sources import AgentSource, SourceError
from jaxcook.web.games import GameConfig, GameConfigError
from jaxcook.web.partners import Partner, load_partner
from jaxcook.web.server import PlayServer, ServerConfig

# 100-step games, soups cook in 5: neither is the default (400, 20)
ODD = dict(layout="cramped_room", num_envs=4, rollout_len=50, horizon=100, cook_time=5, total_env_steps=4 * 50 * 4,
           num_minibatches=2, update_epochs=1, hidden=(16, 16), checkpoint_fractions=(0.5, 1.0))


@pytest.fixture(scope="module")
def odd_run(tmp_path_factory):
    cfg = ppo_config(**ODD)
    out = tmp_path_factory.mktemp("odd") / "run"
    train_population(cfg, [0, 1], out, chunk_updates=2, eval_games=2, log=lambda s: None)
    return cfg, out


def test_a_spec_is_validated_and_round_trips():
    spec = EnvSpec("simple", horizon=100, cook_time=5, obs="lossless26")
    assert spec.layout == "cramped_room" and EnvSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    p = spec.params()
    assert (int(p.horizon), int(p.cook_time)) == (100, 5) and spec.env().obs == "lossless26" and spec.reads_horizon
    for bad, what in ((dict(layout="mars"), "unknown layout"), (dict(rules="2020"), "rule set"),
                      (dict(cook_time=0), "cook_time"), (dict(horizon=2.5), "horizon"), (dict(obs="pixels"), "obs")):
        with pytest.raises(EnvSpecError, match=what):
            EnvSpec(**bad)
    with pytest.raises(EnvSpecError, match=r"x: env specs differ \(cook_time 5 vs 20\)"):
        spec.require(EnvSpec(obs="lossless26", horizon=100), "x")


def test_checkpoints_from_before_specs_derive_theirs():
    # the zoo's agents were saved before specs were stored: layout/rules/obs + the config's horizon and cook time
    for name in ("fcp/cramped_room", "h_proxy/cramped_room"):
        meta = read_metadata(zoo.locate(name))
        assert "env" not in meta
        agent = zoo.load(name)
        assert agent.env == EnvSpec("cramped_room", "2019", 400, 20, meta["obs"])


def test_run_directory_names_are_parsed_in_one_place(tmp_path):
    assert checkpoint_name(3, 1) == "seed3_ckpt1.ckpt" and parse_checkpoint_name("a/b/seed3_ckpt1.ckpt") == (3, 1)
    assert parse_checkpoint_name("seed3_ckpt1.ckpt.tmp") is None and parse_checkpoint_name("seedx_ckpt1.ckpt") is None
    run = RunDir(tmp_path)
    for s, k in ((10, 0), (2, 1), (2, 0)):
        run.checkpoint(s, k).parent.mkdir(exist_ok=True)
        run.checkpoint(s, k).write_bytes(b"")
    (run.population / "seed2_ckpt1.ckpt.123.tmp").write_bytes(b"")  # an interrupted save is no checkpoint
    assert list(run.kept()) == [(2, 0), (2, 1), (10, 0)] and list(run.kept(seeds=[10])) == [(10, 0)]
    assert [p.name for p in run.checkpoint_paths(final_only=True)] == ["seed2_ckpt1.ckpt"]


def test_the_spec_is_stored_whole_and_an_older_run_json_still_resumes(odd_run):
    cfg, out = odd_run
    spec = EnvSpec("cramped_room", "2019", 100, 5, "featurized96")
    assert cfg.env_spec == spec and RunDir(out).env_spec() == spec
    for p in checkpoint_paths([out]):
        assert read_metadata(p)["env"] == spec.to_dict()
    _, _, _, meta = load_policies(checkpoint_paths([out]))
    assert meta["env"] == spec.to_dict()
    run = json.loads((out / "run.json").read_text())
    del run["env"]  # as every run.json before specs were stored
    (out / "run.json").write_text(json.dumps(run))
    res = train_population(cfg, [0, 1], out, allow_finished=True, log=lambda s: None)
    assert res.finished and json.loads((out / "run.json").read_text())["env"] == spec.to_dict()


def test_crossplay_play_data_and_style_features_use_the_agents_spec(odd_run, monkeypatch, tmp_path):
    from jaxcook.evaluation import crossplay
    from jaxcook.styles import features

    cfg, out = odd_run
    seen = []

    def spy(real, at=-1):  # at: the position of the game length among the arguments (or the keyword horizon)
        def call(*args, **kwargs):
            params = next(a for a in args if hasattr(a, "cook_time"))
            horizon = kwargs.get("horizon", args[at])
            seen.append((int(params.horizon), int(params.cook_time), horizon))
            return real(*args, **kwargs)
        return call

    monkeypatch.setattr(crossplay, "cross_play", spy(crossplay.cross_play))
    res = crossplay.crossplay_table(checkpoint_paths([out]), checkpoint_paths([out], final_only=True), games=1)
    assert res["env"]["horizon"] == 100 and seen[-1] == (100, 5, 100)

    playdata = load_script("cluster/playdata.py")
    monkeypatch.setattr(playdata, "play_table", spy(playdata.play_table))
    playdata.main(["--population", str(out), "--games", "2", "--out", str(tmp_path / "pd")])
    assert seen[-1] == (100, 5, 100)
    assert json.loads((tmp_path / "pd.json").read_text())["env"]["cook_time"] == 5

    monkeypatch.setattr(features, "population_style_table", spy(features.population_style_table, at=7))
    features.agent_style_table([str(out)], games=2)
    assert seen[-1] == (100, 5, 100)


def test_the_server_refuses_a_game_the_partner_was_not_trained_for(odd_run, tmp_path):
    _, out = odd_run
    p = load_partner(str(out))
    assert p.env == EnvSpec("cramped_room", "2019", 100, 5, "featurized96")
    assert p.mismatch("2019", 5, 60) is None  # a featurized agent does not read the horizon: any game length
    why = p.mismatch("2019", 20, 400)
    assert why == (f"partner {p.name!r} was trained with cook_time 5, the game has 20 (set the game's rules, "
                   "cook_time and steps to its own)")
    grid = Partner("g", "ppo", p.policy, p.params, "cramped_room", env=EnvSpec(horizon=100, obs="lossless26"))
    assert "horizon 100, the game has 400" in grid.mismatch("2019", 20, 400)
    server = PlayServer(ServerConfig(db=tmp_path / "g.sqlite", admin_token="t" * 32, partners=(p,),
                                     layouts=("cramped_room",), warm_all=False))
    with pytest.raises(GameConfigError, match="^" + re.escape(why) + "$"):
        asyncio.run(server.create_game(GameConfig(layout="cramped_room", seats=(p.name, "human")), [None]))


def test_one_grammar_for_the_server_and_the_study(odd_run, tmp_path):
    _, out = odd_run
    for spec, kind in (("random", "random"), ("scripted:0.2", "scripted"), ("human", "human"),
                       ("zoo:fcp/cramped_room", "zoo"), (str(out), "run"),
                       (str(out / "population" / "seed1_ckpt0.ckpt"), "checkpoint")):
        assert AgentSource.parse(spec).kind == kind
    assert AgentSource.parse("run", root=out.parent).spec == str(out)  # relative to a study file's directory
    loaded = AgentSource.parse(str(out)).load()
    assert loaded.kind == "ppo" and loaded.env.cook_time == 5
    ref = load_policies([out / "population" / "seed0_ckpt1.ckpt"])[1]  # the first seed's final checkpoint
    for a, b in zip(jax.tree.leaves(loaded.params), jax.tree.leaves(ref)):
        assert (a == b[0]).all()
    for bad, msg in (("scripted:x", "needs a number"), (str(tmp_path), "not a run"), ("zoo:fcp/mars", "zoo holds")):
        with pytest.raises(SourceError, match=msg):
            AgentSource.parse(bad)
