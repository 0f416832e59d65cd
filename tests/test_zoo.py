"""The zoo (``jaxcook.zoo``): every shipped agent loads, its card describes its own checkpoint, and the card's
numbers replay from the checkpoint (a chunk of its games, exactly); bad names and foreign layouts are refused
with a line that says what exists; ``zoo:`` works wherever a partner spec goes."""

from __future__ import annotations

import hashlib
import json

import jax
import numpy as np
import pytest
from script_helpers import load_script

from jaxcook import zoo
from jaxcook.agents.policy import BCPolicy, NetworkPolicy
from jaxcook.io.checkpoints import read_metadata
from jaxcook.web.partners import PartnerError, default_partners, load_partner
from jaxcook.zoo import build
from jaxcook.zoo.build import CHUNK, replay_chunk, replay_pairings
from jaxcook.zoo.recipe import KINDS, RECIPES

AGENTS = zoo.list_agents()
LAYOUTS = sorted({n.split("/")[1] for n in AGENTS})


@pytest.fixture(scope="module", autouse=True)
def replays_compiled_at_llvm_o1():
    """The replays' game loops compiled at XLA's backend optimisation level 1 in this file, not the suite's 0
    (``tests/conftest.py``): the card replays are run-bound (400 games of featurized play per layout), 8x slower
    in code built at level 0 (10.4 vs 1.3 s a call); at 1 a layout's compile and run take 11.5 s, against 17 s. The
    same functions and graph; the cards' games are matched exactly either way."""
    fast = {"compiler_options": {"xla_backend_optimization_level": 1}}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(build, "_play_pairings", jax.jit(build._play_pairings.__wrapped__,
                                                    static_argnames=("policy", "num_games"), **fast))
        mp.setattr(build, "jit_play_both_seats", jax.jit(
            build.jit_play_both_seats.__wrapped__, static_argnames=("policy_a", "policy_b", "num_games", "horizon"),
            **fast))
        yield


def test_the_zoo_ships_agents_with_cards():
    assert AGENTS, "the zoo is empty (python train/zoo.py)"
    assert "fcp/cramped_room" in AGENTS
    for name in AGENTS:
        kind, layout = name.split("/")
        assert kind in KINDS and layout in RECIPES
        d = zoo.ZOO_DIR / kind / layout
        card = json.loads((d / "card.json").read_text())
        assert card["name"] == name and card["layout"] == layout and (d / "card.md").is_file()
        assert card["sha256"] == hashlib.sha256((d / "agent.ckpt").read_bytes()).hexdigest(), name
        assert read_metadata(d / "agent.ckpt")["layout"] == layout
        assert card["command"].startswith("python train/") and card["commit"] and card["env"]["horizon"] == 400
        s = card["scores"]
        for pair in s["pairs"].values():  # the headline numbers are the means of the games the card lists
            games = np.asarray(pair["games"])
            assert games.shape == (s["games_per_seating"] // CHUNK, 2, CHUNK)
            assert pair["mean"] == pytest.approx(games.mean()) and pair["seat1"] == pytest.approx(games[:, 1].mean())
        assert s["self_play"] == s["pairs"][name]["mean"]


@pytest.mark.slow
@pytest.mark.parametrize("layout", LAYOUTS)
def test_each_cards_numbers_replay_from_its_checkpoint(layout):
    """Chunk 0 (8 games in each seat) of every pairing on each card of the layout (each agent with itself, with
    H_proxy and with every other zoo agent of the layout), replayed from the shipped checkpoints: the returns the
    card lists, game for game. All of a layout's pairings are one call of one compiled program (a compile per
    layout shape), not a game loop per combination of policy kinds."""
    agents = {n.split("/")[0]: zoo.load(n) for n in AGENTS if n.endswith("/" + layout)}
    pairings = [(a, b) for a in agents for b in agents]
    seed = agents["fcp"].card["scores"]["seed"]
    assert all(a.card["scores"]["seed"] == seed for a in agents.values())
    got = replay_pairings(agents, pairings, seed, 0)
    assert got.shape == (len(pairings), 2, CHUNK)
    for (kind, other), g in zip(pairings, got):
        card = agents[kind].card["scores"]["pairs"][f"{other}/{layout}"]
        np.testing.assert_array_equal(g, np.asarray(card["games"][0]), err_msg=f"{kind} with {other} on {layout}")


def test_one_program_plays_a_pairing_as_its_own_game_loop():
    """The shared program (EitherPolicy, all pairings in one call) plays a pairing as the pairing's own game loop
    does (replay_chunk): the network agent with the BC agent in both seatings, on a chunk no card test replays
    (chunk 3; the call has the card test's shapes, so it reuses that compile), and the cards' chunk 3 of the rest."""
    agents = {n.split("/")[0]: zoo.load(n) for n in AGENTS if n.endswith("/cramped_room")}
    pairings = [(a, b) for a in agents for b in agents]
    got = dict(zip(pairings, replay_pairings(agents, pairings, 0, 3)))
    np.testing.assert_array_equal(got[("fcp", "h_proxy")], replay_chunk(agents["fcp"], agents["h_proxy"], 0, 3))
    for (a, b), g in got.items():
        np.testing.assert_array_equal(g, np.asarray(agents[a].card["scores"]["pairs"][f"{b}/cramped_room"]["games"][3]))
    assert not np.array_equal(got[("fcp", "h_proxy")],
                              np.asarray(agents["fcp"].card["scores"]["pairs"]["h_proxy/cramped_room"]["games"][0]))


def test_loading_and_refusals():
    a = zoo.load("zoo:fcp/cramped_room")
    assert a.kind == "fcp" and a.layout == "cramped_room" and isinstance(a.policy, NetworkPolicy)
    assert zoo.load("fcp/simple", layout="cramped_room").name == "fcp/cramped_room"  # either naming scheme
    if "h_proxy/cramped_room" in AGENTS:
        assert isinstance(zoo.load("h_proxy/cramped_room").policy, BCPolicy)
    with pytest.raises(zoo.ZooError, match=r"no kind 'wizard'.*the zoo holds \[.*'fcp/cramped_room'"):
        zoo.load("zoo:wizard/cramped_room")
    with pytest.raises(zoo.ZooError, match=r"no fcp agent for layout 'nowhere'; the zoo holds"):
        zoo.load("zoo:fcp/nowhere")
    with pytest.raises(zoo.ZooError, match="a zoo name is KIND/LAYOUT"):
        zoo.load("zoo:fcp")
    with pytest.raises(zoo.ZooError, match="was trained on cramped_room, not counter_circuit; it plays only its own"):
        zoo.load("zoo:fcp/cramped_room", layout="counter_circuit")


def test_zoo_is_a_partner_spec_and_the_play_servers_default():
    p = load_partner("zoo:fcp/cramped_room")
    assert p.layout == "cramped_room" and p.kind == "ppo" and "zoo agent" in p.description
    assert load_partner("zoo:fcp/cramped_room", name="coach").name == "coach"
    with pytest.raises(PartnerError, match=r"--partner zoo:fcp/mars: .*the zoo holds"):
        load_partner("zoo:fcp/mars")
    specs = default_partners()
    assert specs[-2:] == ["scripted", "random"]
    assert specs[:-2] == [f"zoo:{n}" for n in AGENTS if n.startswith("fcp/")]


def test_a_layouts_own_entropy_reaches_its_commands(capsys):
    """counter_circuit's budget carries an entropy bonus: the scripts with layout budgets take it when the command
    names none (a float flag), keep a given one, and the zoo's commands pass it (explicit in every card)."""
    import argparse

    from jaxcook.rl.budgets import LAYOUT_BUDGETS
    from jaxcook.rl.cli import add_ppo_args, config_from_args
    from jaxcook.rl.ppo import PPOConfig
    from jaxcook.zoo.recipe import fcp_command, ppo_bc_command

    cc = LAYOUT_BUDGETS["counter_circuit"]
    assert cc["ent_coef"] != PPOConfig.ent_coef
    p = argparse.ArgumentParser()
    add_ppo_args(p, warm_up=True, layout_budgets=True)
    for name in ("counter_circuit", "random3"):
        cfg = config_from_args(p.parse_args(["--layout", name]))
        assert (cfg.ent_coef, cfg.total_env_steps, cfg.shaping_horizon) == (
            cc["ent_coef"], cc["total_env_steps"], cc["shaping_horizon"])
    assert config_from_args(p.parse_args(["--layout", "counter_circuit", "--ent-coef", "0.015"])).ent_coef == 0.015
    assert config_from_args(p.parse_args(["--layout", "cramped_room"])).ent_coef == PPOConfig.ent_coef
    r = RECIPES["counter_circuit"]
    for cmd in (fcp_command(r, zoo.ZOO_DIR), ppo_bc_command(r, zoo.ZOO_DIR)):
        assert float(cmd[cmd.index("--ent-coef") + 1]) == cc["ent_coef"]
    assert "--ent-coef" not in fcp_command(RECIPES["cramped_room"], zoo.ZOO_DIR)
    with pytest.raises(SystemExit):  # train/fcp.py takes the layout's budget too (stage 1; stage 2 inherits it)
        load_script("train/fcp.py").main(["--help"])
    assert "(default: the layout's budget: 0.01; counter_circuit 0.03" in " ".join(capsys.readouterr().out.split())
    for lay, recipe in RECIPES.items():  # the recipe repeats each layout's budget beyond its steps, exactly
        flags = dict(zip(recipe.extra_flags[::2], recipe.extra_flags[1::2]))
        own = {k: v for k, v in LAYOUT_BUDGETS.get(lay, {}).items() if k not in ("total_env_steps", "shaping_horizon")}
        assert {k: float(v) for k, v in flags.items()} == {"--" + k.replace("_", "-"): v for k, v in own.items()}, lay
