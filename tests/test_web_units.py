"""The play server's parts without a server: client messages, the state codec, game configs, partners from
their files, and the batched tick (against the per-game dynamics, with padding, pauses and per-game carries)."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_web_helpers import LAYOUT, LAYOUTS, partners

from jaxcook.agents.policy import BCPolicy, NetworkPolicy, RandomPolicy, ScriptedPolicy
from jaxcook.archetypes.agent import AAAgent
from jaxcook.env import make_params, transition
from jaxcook.env.interop import state_from_arrays
from jaxcook.env.layouts import build_layout, layout_spec
from jaxcook.env.types import Action
from jaxcook.web.codec import StateCodeError, decode_state, encode_states
from jaxcook.web.games import Arena, GameConfig, GameConfigError, TickEngine
from jaxcook.web.messages import (
    MAX_MESSAGE_CHARS,
    Hello,
    Key,
    MessageError,
    Ping,
    parse_client_message,
    parse_play_request,
)
from jaxcook.web.partners import PartnerError, load_partner

TOKEN = "A" * 32


# ------------------------------------------------------------------------------------------- messages

def test_good_messages_parse_into_typed_values():
    assert parse_client_message(json.dumps({"type": "hello", "token": TOKEN})) == Hello(TOKEN)
    assert parse_client_message('{"type":"key","action":5,"t":123.5}') == Key(5, 123.5)
    assert parse_client_message('{"type":"key","action":0}') == Key(0, None)
    assert parse_client_message('{"type":"ping","id":7}') == Ping(7)


@pytest.mark.parametrize("text, code", [
    ("{not json", "bad_json"),
    ("[1, 2]", "not_an_object"),
    ('"key"', "not_an_object"),
    ('{"type": "move", "action": 1}', "unknown_type"),
    ('{"action": 1}', "unknown_type"),
    ('{"type": "key", "action": 6}', "bad_field"),
    ('{"type": "key", "action": -1}', "bad_field"),
    ('{"type": "key", "action": true}', "bad_field"),
    ('{"type": "key", "action": 1.0}', "bad_field"),
    ('{"type": "key", "action": "5"}', "bad_field"),
    ('{"type": "key"}', "bad_field"),
    ('{"type": "key", "action": 1, "t": "now"}', "bad_field"),
    ('{"type": "key", "action": 1, "t": -5}', "bad_field"),
    ('{"type": "key", "action": 1, "seat": 1}', "unknown_field"),
    ('{"type": "key", "action": 1, "game": 3}', "unknown_field"),
    ('{"type": "hello", "token": "../../etc/passwd"}', "bad_field"),
    ('{"type": "hello", "token": 5}', "bad_field"),
    ('{"type": "ping", "id": 99999999999}', "bad_field"),
    ('{"type": "key", "action": 1, "pad": "' + "x" * MAX_MESSAGE_CHARS + '"}', "too_big"),
    ("[" * 100000 + "]" * 100000, "too_big"),
    (b'{"type": "key", "action": 1}', "binary"),
])
def test_bad_messages_are_refused_with_a_reason(text, code):
    with pytest.raises(MessageError) as e:
        parse_client_message(text)
    assert e.value.code == code


def test_nan_and_infinite_client_times_are_refused():
    for t in ("NaN", "Infinity", "1e400"):
        with pytest.raises(MessageError, match="'t' must be"):
            parse_client_message('{"type": "key", "action": 1, "t": %s}' % t)


def test_play_request_validation():
    assert parse_play_request(b'{"partner": "ppo", "layout": "cramped_room"}').partner == "ppo"
    for body, match in [(b'{"partner": "../runs/x"}', "'partner' must be"), (b'{"partner": "a b"}', "'partner'"),
                        (b'{"partner": "ppo", "path": "/etc"}', "unknown field"),
                        (b'{"partner": "ppo", "layout": "X\\nO"}', "'layout'"), (b"\xff\xfe", "UTF-8"),
                        (b"x" * 5000, "limit")]:
        with pytest.raises(MessageError, match=match):
            parse_play_request(body)


# ---------------------------------------------------------------------------------------------- codec

def test_codec_refuses_states_off_the_layout():
    terrain = np.asarray(build_layout(layout_spec(LAYOUT)).terrain)
    for text, match in [('{"p": [[0, 0, 0, 0, 0, 0], [1, 2, 0, 0, 0, 0]], "o": []}', "not on a floor"),
                        ('{"p": [[1, 2, 0, 0, 0, 0]], "o": []}', "2 players"),
                        ('{"p": [[1, 2, 0, 0, 0, 0], [3, 1, 0, 0, 0, 0]], "o": [[1, 1, 1, 0, 0, 0]]}', "counter"),
                        ('{"p": [[1, 2, 0, 9, 0, 0], [3, 1, 0, 0, 0, 0]], "o": []}', "held object"),
                        ('{"q": 1}', "malformed")]:
        with pytest.raises(StateCodeError, match=match):
            decode_state(text, terrain)


# ------------------------------------------------------------------------------------------- configs

def test_game_config_validation_names_the_field():
    names = {"ppo": None}
    assert GameConfig(layout="simple", seats=("human", "ppo")).validate(names).layout == "cramped_room"
    for kwargs, match in [({"layout": "nowhere"}, "layout"), ({"seats": ("ppo", "ppo")}, "at least one seat"),
                          ({"seats": ("human", "ghost")}, "unknown partner 'ghost'"), ({"steps": 0}, "steps"),
                          ({"tick_hz": 0.0}, "tick_hz"), ({"rules": "2020"}, "rules"),
                          ({"on_disconnect": "explode"}, "on_disconnect"), ({"grace_s": -1}, "grace_s"),
                          ({"cook_time": 500}, "cook_time"), ({"seats": ("human",)}, "two seats")]:
        with pytest.raises(GameConfigError, match=match):
            dataclasses.replace(GameConfig(seats=("human", "ppo")), **kwargs).validate(names)
    with pytest.raises(GameConfigError, match="not served here"):
        GameConfig(seats=("human", "human")).validate({}, layouts=("counter_circuit",))


# ------------------------------------------------------------------------------------------- partners

@pytest.fixture(scope="module")
def shared_partners():
    return {p.name: p for p in partners()}


def test_every_kind_of_partner_loads_from_what_training_writes(shared_partners):
    p = shared_partners
    assert isinstance(p["random"].policy, RandomPolicy) and isinstance(p["scripted"].policy, ScriptedPolicy)
    assert isinstance(p["ppo"].policy, NetworkPolicy) and p["ppo"].layout == LAYOUT
    assert isinstance(p["bc"].policy, BCPolicy) and p["bc"].policy.stuck_time == 3  # the unstuck rule
    assert isinstance(p["aa"].policy, AAAgent) and p["aa"].policy.num_models == 2
    assert p["scripted"].per_game_params and not p["ppo"].per_game_params
    assert load_partner("scripted:0.3").policy.epsilon == 0.3
    public = p["ppo"].public()
    assert set(public) == {"name", "kind", "description", "layout"} and "selfplay_run" not in json.dumps(public)


def test_a_run_directory_means_its_first_seeds_final_checkpoint(shared_partners, tmp_path):
    from test_web_helpers import partner_specs

    run = partner_specs()["ppo"]
    direct = load_partner(f"{run}/population/seed0_ckpt1.ckpt")
    via_run = shared_partners["ppo"]
    for a, b in zip(jax.tree.leaves(direct.params), jax.tree.leaves(via_run.params)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("spec, match", [
    ("nowhere/at/all", "no such file"), ("scripted:lots", "needs a number"), ("scripted:2", r"\[0, 1\]"),
    ("", "non-empty"),
])
def test_bad_partner_specs_name_the_problem(spec, match):
    with pytest.raises(PartnerError, match=match):
        load_partner(spec)


def test_a_directory_that_is_no_run_or_a_broken_checkpoint_is_named(tmp_path):
    with pytest.raises(PartnerError, match="not a run"):
        load_partner(str(tmp_path))
    (tmp_path / "x.ckpt").write_bytes(b"garbage")
    with pytest.raises(PartnerError, match="bad magic"):
        load_partner(str(tmp_path / "x.ckpt"))
    (tmp_path / "coop.json").write_text("{}")
    with pytest.raises(PartnerError, match="not a coop.json"):
        load_partner(str(tmp_path / "coop.json"))


# ---------------------------------------------------------------------------------------------- the tick

@pytest.fixture(scope="module")
def mixed_engine():
    """The shared partners over two layouts of different sizes (padded to 5 x 8): the tests' one compile."""
    e = TickEngine(partners(), LAYOUTS, (8,))
    e.warm(8)
    return e


def test_the_batched_tick_steps_every_game_as_the_per_game_dynamics_do(mixed_engine):
    e = mixed_engine
    arena = Arena(e)
    games = [("cramped_room", "scripted", 1), ("counter_circuit", "random", 0), ("counter_circuit", None, 0),
             ("cramped_room", "scripted", 0)]
    for i, (layout, partner, seat) in enumerate(games):
        assert arena.add(f"g{i}", layout, "2019", 20, 100, partner, seat) == i
    assert e.shape == (5, 8)
    rng = np.random.default_rng(0)
    params = {name: make_params(name) for name in ("cramped_room", "counter_circuit")}
    served = 0
    step = jax.jit(transition)
    for t in range(80):
        before = jax.tree.map(lambda x: x[:4].copy(), arena.state)
        for slot in range(4):
            arena.set_key(slot, 0, int(rng.integers(6)), None, 0.0)
            arena.set_key(slot, 1, int(rng.integers(6)), None, 0.0)
        keys = arena.keys.copy()
        out = arena.run(*arena.snapshot())
        for slot, (layout, partner, seat) in enumerate(games):
            joint = out.joint[slot]
            if partner is None:
                np.testing.assert_array_equal(joint, keys[slot])  # human-human: both keys as sent
            else:
                assert joint[1 - seat] == keys[slot, 1 - seat]  # the person's key; the AI plays the other seat
            h, w = params[layout].layout.terrain.shape
            one = state_from_arrays({k: (getattr(before, k)[slot][:h, :w] if getattr(before, k).ndim == 3
                                         else getattr(before, k)[slot]) for k in
                                     ("pos", "dir", "held", "held_soup", "obj", "soup_onions", "soup_tomatoes",
                                      "soup_tick", "time")})
            want, info = step(one, jnp.asarray(joint), params[layout])
            for k in ("pos", "dir", "held", "held_soup", "obj", "soup_onions", "soup_tick", "time"):
                got = getattr(arena.state, k)[slot]
                got = got[:h, :w] if got.ndim == 2 and k not in ("pos", "held_soup") else got
                np.testing.assert_array_equal(got, np.asarray(getattr(want, k)), err_msg=f"slot {slot} t {t} {k}")
            np.testing.assert_array_equal(out.sparse[slot], np.asarray(info.sparse_by_player))
            served += int(out.sparse[slot].sum() > 0)
            text = encode_states(arena.state, np.asarray([slot]))[0]  # the codec round-trips every state
            back = decode_state(text, np.asarray(params[layout].layout.terrain), step=t + 1)
            for k, v in back.items():
                np.testing.assert_array_equal(v, np.asarray(getattr(want, k)), err_msg=f"codec {k}")
    assert served >= 1  # the scripted cook delivered in a padded batch


def test_paused_and_empty_slots_do_not_move_and_keys_do_not_queue(mixed_engine):
    arena = Arena(mixed_engine)
    a = arena.add("a", "cramped_room", "2019", 20, 100, None, 0)
    b = arena.add("b", "cramped_room", "2019", 20, 100, None, 0)
    arena.active[b] = False  # paused
    arena.set_key(a, 0, Action.EAST, 1.0, 2.0)
    arena.set_key(a, 0, Action.NORTH, 3.0, 4.0)  # the latest key of the tick replaces the first
    arena.set_key(b, 0, Action.EAST, None, 0.0)
    before = jax.tree.map(np.copy, arena.state)
    out = arena.run(*arena.snapshot())
    assert out.joint[a].tolist() == [Action.NORTH, Action.STAY]
    assert out.key_client[a].tolist()[0] == 3.0 and np.isnan(out.key_client[a, 1])
    for k in ("pos", "dir", "time"):
        np.testing.assert_array_equal(getattr(arena.state, k)[b], getattr(before, k)[b])
        np.testing.assert_array_equal(getattr(arena.state, k)[5], getattr(before, k)[5])
    out = arena.run(*arena.snapshot())  # no key this tick: STAY
    assert out.joint[a].tolist() == [Action.STAY, Action.STAY]


def test_games_coming_and_going_never_recompile(mixed_engine):
    e = mixed_engine
    arena = Arena(e)
    arena.run(*arena.snapshot())
    size = e.fn._cache_size()
    for i in range(30):
        layout, partner = ["cramped_room", "counter_circuit"][i % 2], ["scripted", None][i % 2]
        slot = arena.add(i, layout, "2019", 20, 50 + i, partner, 1)
        arena.run(*arena.snapshot())
        if i % 3 == 2:
            arena.remove(slot)
        if arena.live == 8:
            for s in range(8):
                arena.remove(s)
    assert e.fn._cache_size() == size
    assert arena.free_slot() is not None


def test_the_aa_agents_memory_is_kept_per_game_and_reset_for_a_new_one(mixed_engine):
    arena = Arena(mixed_engine)
    for i in range(3):
        arena.add(i, LAYOUT, "2019", 20, 200, "aa", 1)
    bc = arena.add("bc", LAYOUT, "2019", 20, 200, "bc", 1)
    aa_carry = lambda: jax.tree.map(np.asarray, arena.carries[4])  # noqa: E731
    rng = np.random.default_rng(1)
    stays = np.zeros(3, int)
    for _ in range(40):
        for slot in range(3):
            key = int(rng.integers(6))
            stays[slot] += key == Action.STAY
            arena.set_key(slot, 0, key, None, 0.0)
        arena.run(*arena.snapshot())
    c = aa_carry()
    # every AA game counted its 40 steps of model use; the BC game's AA row never moved
    assert (c.usage[:3].sum(1) == 40).all() and c.usage[bc].sum() == 0
    # and saw its person's actions: each STAY counted (the alignment's fifth feature)
    assert c.stays[:3].tolist() == stays.tolist() and c.stays[bc] == 0
    hist = jax.tree.map(np.asarray, arena.carries[3])  # the BC partner's unstuck history advanced in its slot only
    assert hist.count[bc] == 4 and hist.count[0] == 0
    arena.remove(1)
    arena.add("new", LAYOUT, "2019", 20, 200, "aa", 1)  # reuses slot 1: starts with a fresh carry
    arena.active[[0, 2, 3]] = False
    arena.run(*arena.snapshot())
    fresh = aa_carry()
    assert fresh.usage[1].sum() == 1 and (fresh.usage[0] == c.usage[0]).all()  # reset there, kept where paused
