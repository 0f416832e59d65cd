"""The app in-process (Starlette's test client, real websockets protocol over ASGI, a temporary database):
games played, recorded, exported and replayed; sessions and seats; disconnects; bad input; the admin side."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import re
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect
from test_web_helpers import LAYOUT, server_config, wait_until

import jaxcook.sources as sources_module
from jaxcook.env import make_params, transition
from jaxcook.env.interop import state_from_arrays
from jaxcook.env.types import Action
from jaxcook.human.data import load_human_data
from jaxcook.styles.features import human_style_table
from jaxcook.web import partners as partners_module
from jaxcook.web.app import STATIC, create_app
from jaxcook.web.export import game_ids, read_game, to_2019_frame, write_2019_pickle, write_gif, write_jsonl
from jaxcook.web.games import GameConfig
from jaxcook.web.server import Connection, PlayServer
from jaxcook.web.storage import open_readonly
from jaxcook.web.transport import Outbox

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")
JSON = {"content-type": "application/json"}
FIELDS = ("pos", "dir", "held", "held_soup", "obj", "soup_onions", "soup_tomatoes", "soup_tick")


@pytest.fixture
def client(tmp_path):
    cfg = server_config(tmp_path / "games.sqlite", steps=40, tick_hz=40.0)
    with TestClient(create_app(cfg)) as c:
        c.cfg = cfg
        c.server = c.app.state.server
        yield c


def admin(c) -> dict:
    return {"authorization": f"Bearer {c.cfg.admin_token}"}


def hello(ws, token):
    ws.send_text(json.dumps({"type": "hello", "token": token}))
    w = ws.receive_json()
    assert w["type"] == "welcome", w
    return w


def play_to_end(ws, keys=lambda step: None, until_over=True):
    """Receive until the game is over; ``keys(step)`` -> an action to send after each state (or None)."""
    states, sent, msgs = [], [], []
    while True:
        m = ws.receive_json()
        msgs.append(m)
        if m["type"] == "state":
            states.append(m)
            a = keys(m["step"])
            if a is not None:
                ws.send_text(json.dumps({"type": "key", "action": a, "t": time.time() * 1000}))
                sent.append(a)
        elif m["type"] == "over" and until_over:
            return states, sent, msgs


def replay_mismatches(data_dir, cache_dir) -> tuple[int, int]:
    """(rows, mismatches) replaying every exported transition through the 2019 rules, as the human data is."""
    rows = bad = 0
    for tr in load_human_data("train", data_dir=data_dir, cache_dir=cache_dir):
        params = make_params(tr.layout, "2019")
        nxt, info = jax.jit(jax.vmap(transition, in_axes=(0, 0, None)))(state_from_arrays(tr.states),
                                                                         jnp.asarray(tr.actions), params)
        wrong = np.zeros(len(tr.actions), bool)
        for k in FIELDS:
            wrong |= (np.asarray(getattr(nxt, k)) != tr.next_states[k]).reshape(len(wrong), -1).any(1)
        wrong |= np.asarray(info.sparse_by_player).sum(1) != tr.rewards
        rows += len(wrong)
        bad += int(wrong.sum())
    return rows, bad


def test_a_game_is_played_recorded_and_exported_in_the_2019_format(client, tmp_path):
    r = client.post("/api/play", json={"partner": "scripted"})
    assert r.status_code == 200, r.text
    token, gid = r.json()["token"], r.json()["game"]
    moves = [Action.EAST, Action.NORTH, Action.WEST, Action.INTERACT, Action.SOUTH]
    with client.websocket_connect("/ws") as ws:
        w = hello(ws, token)
        assert w["seat"] == 0 and w["layout"]["grid"][0] == "XXPXX" and w["steps"] == 40
        assert [s["kind"] for s in w["seats"]] == ["human", "scripted"] and "source" not in json.dumps(w)
        states, sent, msgs = play_to_end(ws, keys=lambda step: moves[step % 5] if step % 2 else None)
    over = msgs[-1]
    assert over["status"] == "over" and over["steps"] == 40 and [m["step"] for m in states][-1] == 40
    statuses = [m["status"] for m in msgs if m["type"] == "status"]
    assert statuses[-1] == "playing"
    g = read_game(client.cfg.db, gid)
    assert len(g) == 40 and g.status == "over" and g.seats == ("human", "scripted")
    assert g.participants[0] is not None and g.participants[1] is None
    # the states sent are the states recorded: the state after step k is row k+1's state (or the final state)
    recorded = g.states[1:] + [g.final_state]
    assert [json.dumps(m["state"], separators=(",", ":")) for m in states] == recorded
    # every person's action is a key they sent (or STAY when none came); keys arrived and were timed
    assert set(g.actions[:, 0].tolist()) <= set(moves) | {Action.STAY}
    keyed = ~np.isnan(g.key_server[:, 0])
    assert keyed.sum() >= len(sent) // 2 and (g.actions[~keyed, 0] == Action.STAY).all()
    assert np.isnan(g.key_server[:, 1]).all()  # the AI seat has no keys
    assert (g.lateness >= 0).all() and (np.diff(g.server_time) > 0).all()
    # the 2019 DataFrame: its columns, loaded by the human-data loader, replayed with no mismatch
    df = to_2019_frame(client.cfg.db)
    ref_columns = ["Unnamed: 0", "Unnamed: 0.1", "cur_gameloop", "datetime", "is_leader", "joint_action", "layout",
                   "layout_name", "next_state", "reward", "round_num", "round_type", "score", "state",
                   "time_elapsed", "time_left", "is_wait", "completed", "run", "workerid_num", "reward_norm",
                   "cur_gameloop_total", "reward_norm_total"]
    assert list(df.columns[:23]) == ref_columns and len(df) == 40
    write_2019_pickle(client.cfg.db, tmp_path / "export", "train")
    data = load_human_data("train", data_dir=tmp_path / "export", cache_dir=tmp_path / "cache")
    assert data.report["rows"] == 40 and data.report["skipped"] == {}
    assert replay_mismatches(tmp_path / "export", tmp_path / "cache") == (40, 0)
    np.testing.assert_array_equal(data[LAYOUT].actions, g.actions)
    styles = human_style_table(data, source="web")  # recorded games feed the style pipeline as the trials do
    assert len(styles) == 2 and set(styles.game.tolist()) == {gid} and styles.score[0] == g.score[-1]
    assert write_jsonl(client.cfg.db, tmp_path / "games.jsonl") == 40
    line = json.loads((tmp_path / "games.jsonl").read_text().splitlines()[3])
    assert line["step"] == 3 and line["game"] == gid and "players" in eval(line["state_2019"])  # a Python literal
    assert write_gif(client.cfg.db, gid, tmp_path / "g.gif", tile_px=8) == 41
    assert (tmp_path / "g.gif").read_bytes()[:6] == b"GIF89a"


def test_replays_go_to_the_admin_and_to_who_played(client):
    a = client.post("/api/play", json={"partner": "random"}).json()
    b = client.post("/api/play", json={"partner": "random"}).json()
    for t in (a, b):
        with client.websocket_connect("/ws") as ws:
            hello(ws, t["token"])
            play_to_end(ws)
    url = f"/api/games/{a['game']}/replay"
    assert client.get(url).status_code == 403
    assert client.get(url, headers={"authorization": f"Bearer {b['token']}"}).status_code == 403
    mine = client.get(url, headers={"authorization": f"Bearer {a['token']}"})
    assert mine.status_code == 200 and len(mine.json()["states"]) == 41 and mine.json()["score"][0] == 0
    assert client.get(url, headers=admin(client)).json()["game"] == a["game"]
    assert client.get("/api/games/999/replay", headers=admin(client)).status_code == 404
    gif = client.get(f"/api/games/{a['game']}/gif", headers={"authorization": f"Bearer {a['token']}"})
    assert gif.status_code == 200 and gif.content[:3] == b"GIF"
    # the admin: the one-time URL sets an HttpOnly cookie; a wrong token gets nothing
    assert client.get("/api/admin/games").status_code == 403
    assert client.get("/admin?token=" + "x" * 32).status_code == 403
    r = client.get(f"/admin?token={client.cfg.admin_token}", follow_redirects=False)
    assert r.status_code == 303 and "httponly" in r.headers["set-cookie"].lower()
    assert "samesite=strict" in r.headers["set-cookie"].lower()
    client.cookies.set("jaxcook_admin", client.cfg.admin_token)
    games = client.get("/api/admin/games").json()["games"]
    assert {g["id"] for g in games} == {a["game"], b["game"]} and all(g["status"] == "over" for g in games)
    assert client.get(f"/api/admin/games/{a['game']}/jsonl").text.count("\n") == 40
    assert client.get("/admin").status_code == 200
    client.cookies.clear()


def test_a_session_acts_only_for_its_own_seat_of_its_own_game(client):
    p0 = client.post("/api/play", json={"partner": "human"}).json()
    p1 = client.post("/api/play", json={"partner": "human"}).json()
    assert p0["game"] == p1["game"] and (p0["seat"], p1["seat"]) == (0, 1)  # paired in the lobby
    other = client.post("/api/play", json={"partner": "random"}).json()
    with client.websocket_connect("/ws") as w0, client.websocket_connect("/ws") as w1, \
            client.websocket_connect("/ws") as w2:
        assert hello(w0, p0["token"])["seat"] == 0
        assert hello(w1, p1["token"])["seat"] == 1
        hello(w2, other["token"])
        # seat 0 presses EAST every tick, and tries to speak for seat 1 / another game: refused as unknown fields
        w0.send_text(json.dumps({"type": "key", "action": 2, "seat": 1}))
        w0.send_text(json.dumps({"type": "key", "action": 2, "game": other["game"]}))
        states, _, msgs = play_to_end(w0, lambda step: Action.EAST)
        errors = [m for m in msgs if m["type"] == "error"]
        play_to_end(w1)
        play_to_end(w2)
    assert [e["code"] for e in errors] == ["unknown_field", "unknown_field"]
    hh = read_game(client.cfg.db, p0["game"])
    assert hh.seats == ("human", "human") and None not in hh.participants
    assert hh.participants[0] != hh.participants[1]
    assert (hh.actions[:, 1] == Action.STAY).all() and (hh.actions[:, 0] == Action.EAST).sum() > 10
    assert (read_game(client.cfg.db, other["game"]).actions[:, 0] == Action.STAY).all()


def test_unknown_tokens_and_finished_games_are_refused(client):
    with client.websocket_connect("/ws") as ws:
        ws.send_text(json.dumps({"type": "hello", "token": "Z" * 32}))
        assert ws.receive_json()["code"] == "unknown_token"
        assert ws.receive()["code"] == 4401
    with client.websocket_connect("/ws") as ws:
        ws.send_text(json.dumps({"type": "key", "action": 1}))
        assert ws.receive_json()["code"] == "expected_hello"
    t = client.post("/api/play", json={"partner": "random"}).json()
    with client.websocket_connect("/ws") as ws:
        hello(ws, t["token"])
        play_to_end(ws)
    with client.websocket_connect("/ws") as ws:
        ws.send_text(json.dumps({"type": "hello", "token": t["token"]}))
        assert ws.receive_json()["code"] == "no_game"
    again = client.post("/api/play", json={"partner": "random", "token": t["token"]}).json()
    assert again["token"] == t["token"] and again["game"] != t["game"]  # the same participant plays again
    assert client.post("/api/play", json={"partner": "random", "token": "Q" * 32}).status_code == 401


def test_bad_input_is_refused_logged_and_changes_no_other_game(client):
    victim = client.post("/api/play", json={"partner": "scripted"}).json()
    attacker = client.post("/api/play", json={"partner": "scripted"}).json()
    with client.websocket_connect("/ws") as wv, client.websocket_connect("/ws") as wa:
        hello(wv, victim["token"])
        hello(wa, attacker["token"])
        junk = ["{oops", "[]", '{"type":"teleport"}', '{"type":"key","action":17}', '{"type":"key","action":true}',
                '{"type":"key","action":"../../etc/passwd"}', "x" * 5000, '{"type":"hello","token":"' + "A" * 32 + '"}']
        for text in junk:
            wa.send_text(text)
        wa.send_bytes(b"\x00\x01binary")
        for _ in range(400):  # a key flood: rate-limited, then the connection is closed
            wa.send_text('{"type":"key","action":2}')
        codes = []
        with pytest.raises(WebSocketDisconnect):
            while True:
                m = wa.receive_json()
                if m["type"] == "error":
                    codes.append(m["code"])
        states, _, _ = play_to_end(wv, keys=lambda step: Action.NORTH if step % 3 == 0 else None)
    assert {"bad_json", "not_an_object", "unknown_type", "bad_field", "too_big", "binary", "already_bound",
            "rate_limited"} <= set(codes)
    assert [m["step"] for m in states] == list(range(1, 41))  # every tick of the other game, in order
    rejected = client.server.rejected
    assert rejected["rate_limited"] > 50 and rejected["bad_field"] >= 2 and sum(rejected.values()) > 100
    v = read_game(client.cfg.db, victim["game"])
    assert len(v) == 40 and set(v.actions[:, 0].tolist()) <= {Action.NORTH, Action.STAY}
    a_game = client.server.games.get(attacker["game"])
    assert a_game is None or a_game.status == "paused"
    con = open_readonly(client.cfg.db)
    events = [r["kind"] for r in con.execute("SELECT kind FROM events")]
    con.close()
    assert events.count("rejected") >= 8 and events.count("rejected") < 60  # logged, but rate-limited


def test_play_requests_never_reach_a_file_or_a_checkpoint_load(client, monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("a client request reached a loader")

    monkeypatch.setattr(partners_module, "load_partner", refuse)
    monkeypatch.setattr(sources_module, "read_metadata", refuse)
    monkeypatch.setattr(sources_module.AgentSource, "parse", refuse)
    for body, status in [({"partner": "../../etc/passwd"}, 400), ({"partner": "/tmp/x.ckpt"}, 400),
                         ({"partner": "runs"}, 400), ({"partner": "ppo", "layout": "../../x"}, 400),
                         ({"partner": "ppo", "layout": "forced_coordination"}, 400), ({"partner": 3}, 400),
                         ({"partner": "ppo", "token": "../" * 8}, 400)]:
        r = client.post("/api/play", json=body)
        assert r.status_code == status and "error" in r.json(), (body, r.text)
    assert client.post("/api/play", content=b"{" * 3000, headers=JSON).status_code == 413
    assert client.post("/api/play", json={"partner": "ppo"}).status_code == 200  # by name, from the menu
    assert client.post("/api/play", json={"partner": "ppo", "layout": "counter_circuit"}).status_code == 400


def test_a_dropped_connection_pauses_and_a_reconnect_resumes(client):
    t = client.post("/api/play", json={"partner": "scripted"}).json()
    g = client.server.games[t["game"]]
    with client.websocket_connect("/ws") as ws:
        hello(ws, t["token"])
        wait_until(lambda: g.step >= 10, what="10 steps")
    wait_until(lambda: g.status == "paused", what="the pause")
    time.sleep(0.1)  # a tick already under way when the socket dropped still lands
    paused_at = g.step
    time.sleep(0.3)
    assert g.step == paused_at  # a paused game does not tick
    with client.websocket_connect("/ws") as ws:
        w = hello(ws, t["token"])
        assert w["step"] == paused_at and w["state"] is not None
        states, _, msgs = play_to_end(ws)
    assert states[0]["step"] == paused_at + 1 and msgs[-1]["status"] == "over"
    rec = read_game(client.cfg.db, t["game"])
    assert len(rec) == 40 and rec.status == "over"
    con = open_readonly(client.cfg.db)
    kinds = [r["kind"] for r in con.execute("SELECT kind FROM events WHERE game = ?", (t["game"],))]
    con.close()
    assert kinds[:4] == ["connect", "disconnect", "connect", "resume"]


@pytest.mark.parametrize("policy", ["pause", "end", "continue"])
def test_what_a_disconnect_does_is_configured(tmp_path, policy):
    cfg = server_config(tmp_path / "g.sqlite", steps=30, tick_hz=40.0, on_disconnect=policy, grace_s=0.3)
    ended = []
    with TestClient(create_app(cfg)) as c:
        c.app.state.server.end_hooks.append(ended.append)
        t = c.post("/api/play", json={"partner": "random"}).json()
        g = c.app.state.server.games[t["game"]]
        with c.websocket_connect("/ws") as ws:
            hello(ws, t["token"])
            wait_until(lambda: g.step >= 5, what="5 steps")
        wait_until(lambda: ended, timeout=10, what="the game's end")
    (result,) = ended
    assert result.game == t["game"] and result.participants[0] is not None
    if policy == "continue":
        assert (result.status, result.reason, result.steps) == ("over", "completed", 30)
    else:
        assert (result.status, result.reason) == ("aborted", "disconnected") and result.steps < 30
    assert read_game(cfg.db, t["game"]).status == result.status
    assert game_ids(cfg.db) == ([t["game"]] if policy == "continue" else [])


def test_the_lobby_waits_for_a_second_person_beyond_the_grace_period(tmp_path):
    cfg = server_config(tmp_path / "g.sqlite", steps=10, tick_hz=40.0, grace_s=0.3)
    with TestClient(create_app(cfg)) as c:
        first = c.post("/api/play", json={"partner": "human"}).json()
        with c.websocket_connect("/ws") as w0:
            assert hello(w0, first["token"])["status"]["status"] == "waiting"
            time.sleep(0.8)  # longer than the grace period: a connected person waiting is not timed out
            second = c.post("/api/play", json={"partner": "human"}).json()
            assert second["game"] == first["game"]
            with c.websocket_connect("/ws") as w1:
                hello(w1, second["token"])
                states, _, msgs = play_to_end(w0)
                play_to_end(w1)
        assert msgs[-1]["status"] == "over" and len(states) == 10
        lonely = c.post("/api/play", json={"partner": "human"}).json()  # never connects: times out
        wait_until(lambda: lonely["game"] not in c.app.state.server.games, timeout=5, what="the abandoned game")
    assert read_game(cfg.db, lonely["game"]).reason == "nobody came"


def test_a_study_starts_its_own_games_and_hears_when_they_end(tmp_path):
    """The API jaxcook.study builds on: participants, sessions, a game configured by its caller, end hooks."""
    cfg = dataclasses.replace(server_config(tmp_path / "g.sqlite"), open_play=False)
    results = []

    async def on_end(result):
        results.append(result)

    with TestClient(create_app(cfg)) as c:
        server: PlayServer = c.app.state.server
        server.end_hooks.append(on_end)
        assert c.post("/api/play", json={"partner": "random"}).status_code == 403

        async def setup():
            pid = await server.new_participant("P01", {"experience": "intermediate"})
            session = await server.new_session(pid)
            game = await server.create_game(GameConfig(layout="counter_circuit", seats=("scripted", "human"), steps=12,
                                                       tick_hz=50.0, countdown_s=0.0), [session])
            return session, game

        with pytest.raises(Exception, match="trained on cramped_room"):
            c.portal.call(lambda: server.create_game(GameConfig(layout="counter_circuit", seats=("human", "aa")),
                                                     [None]))
        session, game = c.portal.call(setup)
        with c.websocket_connect("/ws") as ws:
            w = hello(ws, session.token)
            assert w["seat"] == 1 and w["tick_hz"] == 50.0 and w["layout"]["name"] == "counter_circuit"
            play_to_end(ws)
        wait_until(lambda: results, what="the hook")
    (r,) = results
    assert (r.game, r.status, r.steps, r.seats) == (game.id, "over", 12, ("scripted", "human"))
    con = open_readonly(cfg.db)
    p = con.execute("SELECT label, info FROM participants WHERE id = ?", (r.participants[1],)).fetchone()
    con.close()
    assert p["label"] == "P01" and json.loads(p["info"]) == {"experience": "intermediate"}


def test_the_server_never_defaults_a_secret_and_guards_its_host(tmp_path):
    with pytest.raises(ValueError, match="admin_token must be set"):
        PlayServer(dataclasses.replace(server_config(tmp_path / "g.sqlite"), admin_token=""))
    cfg = server_config(tmp_path / "g.sqlite")
    with TestClient(create_app(cfg, allowed_hosts=["127.0.0.1", "localhost"]), base_url="http://127.0.0.1") as c:
        assert c.get("/api/menu").status_code == 200
        assert c.get("/api/menu", headers={"host": "evil.example"}).status_code == 400  # DNS rebinding
        page = c.get("/")
        assert "default-src 'self'" in page.headers["content-security-policy"]
        assert page.headers["x-frame-options"] == "DENY"
        menu = c.get("/api/menu").json()
        assert [p["name"] for p in menu["partners"]] == ["scripted", "random", "ppo", "bc", "aa"]
        assert "selfplay_run" not in json.dumps(menu)  # no file paths reach the page
        pal = c.get("/api/palette").json()
        assert pal["players"][0] == [66, 118, 230] and pal["colors"]["onion"] == [242, 198, 62]


def test_every_asset_ships_in_the_package_with_no_outside_url():
    files = sorted(p.name for p in STATIC.iterdir())
    assert {"index.html", "flow.js", "connection.js", "input.js", "draw.js", "replay.js", "replay.html",
            "style.css", "admin.html", "admin.js"} <= set(files)
    for p in STATIC.iterdir():
        text = p.read_text().replace('xmlns="http://www.w3.org/2000/svg"', "")  # a namespace's name, never fetched
        assert not re.search(r"https?://", text), f"{p.name} refers to another origin"
        assert "<script>" not in text and "onclick=" not in text, f"{p.name} has inline script"
        imports = re.findall(r'from "([^"]+)"', text)
        assert all(i.startswith("./") and (STATIC / i[2:]).exists() for i in imports), (p.name, imports)


def test_concurrent_games_share_one_batch(client):
    tokens = [client.post("/api/play", json={"partner": p}).json() for p in ("ppo", "bc", "aa", "scripted", "random")]
    sockets = [client.websocket_connect("/ws") for _ in tokens]
    try:
        for ws, t in zip(sockets, tokens):
            ws.__enter__()
            hello(ws, t["token"])
        loop = client.server.loops[40.0]
        wait_until(lambda: loop.arena.live == 5, what="five live games")
        assert loop.arena.capacity == 8
        for ws in sockets:
            play_to_end(ws)
    finally:
        for ws in sockets:
            ws.__exit__(None, None, None)
    scores = [read_game(client.cfg.db, t["game"]) for t in tokens]
    assert all(len(g) == 40 and g.status == "over" for g in scores)
    assert client.server.engine.fn._cache_size() == 1  # one compiled tick served them all


def test_a_slow_client_only_skips_frames():
    """A browser that reads slowly gets the newest state, and every control message in order: its queue
    never grows with states, so a tick never waits for it."""

    async def fill():
        server = type("S", (), {"config": type("C", (), {"key_burst": 30.0})(), "messages_out": 0,
                                "outbox": Outbox()})()
        conn = Connection(None, server)
        for i in range(1000):
            conn.push(f"state {i}", state=True)
        conn.push("over")
        conn.push("state final", state=True)
        return list(conn.queue)

    assert asyncio.run(fill()) == [(True, "state 999"), (False, "over"), (True, "state final")]


def _games(db) -> int:
    con = open_readonly(db)
    try:
        return con.execute("SELECT COUNT(*) FROM games").fetchone()[0]
    finally:
        con.close()


def test_cross_site_requests_are_refused_and_create_nothing(client):
    """A page on another site can make a visitor's browser POST (text/plain needs no CORS preflight) or open a
    websocket: refused by Origin, or by Sec-Fetch-Site when no Origin came, and a JSON endpoint takes JSON only."""
    body = json.dumps({"partner": "random"})
    refused = [
        ({"origin": "http://evil.example", "content-type": "text/plain"}, 403, "cross-site request refused"),
        ({"origin": "http://evil.example", "content-type": "application/json"}, 403, "evil.example"),
        ({"origin": "null", "content-type": "application/json"}, 403, "cross-site"),  # a sandboxed frame
        ({"origin": "http://testserver.evil.example", "content-type": "application/json"}, 403, "cross-site"),
        ({"origin": "https://testserver:8443", "content-type": "application/json"}, 403, "cross-site"),
        ({"sec-fetch-site": "cross-site", "content-type": "application/json"}, 403, "Sec-Fetch-Site: cross-site"),
        ({"sec-fetch-site": "same-site", "content-type": "application/json"}, 403, "Sec-Fetch-Site: same-site"),
        ({"content-type": "text/plain"}, 415, "expected a JSON body"),
        ({"content-type": "application/x-www-form-urlencoded"}, 415, "expected a JSON body"),
        ({"content-type": "multipart/form-data; boundary=x"}, 415, "expected a JSON body"),
        ({}, 415, "got 'none'"),
    ]
    for headers, status, text in refused:
        r = client.post("/api/play", content=body, headers=headers)
        assert r.status_code == status and text in r.json()["error"], (headers, r.status_code, r.text)
        assert r.headers["x-frame-options"] == "DENY" and "default-src 'self'" in r.headers["content-security-policy"]
    assert _games(client.cfg.db) == 0  # nothing was created
    # the page's own requests: same origin (or no Origin, as curl sends), JSON
    for headers in ({"origin": "http://testserver"}, {"sec-fetch-site": "same-origin"}, {}):
        headers = headers | {"content-type": "application/json; charset=utf-8"}
        r = client.post("/api/play", content=body, headers=headers)
        assert r.status_code == 200, (headers, r.text)
    assert _games(client.cfg.db) == 3
    # a websocket opened from another site is refused before the handshake completes
    token = client.post("/api/play", json={"partner": "random"}).json()["token"]
    with pytest.raises(WebSocketDisconnect) as e:
        with client.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws:
            ws.receive_json()
    assert e.value.code == 1008
    with client.websocket_connect("/ws", headers={"origin": "http://testserver"}) as ws:
        hello(ws, token)


def test_the_public_origin_passes_the_host_and_origin_checks_and_nothing_else_does(tmp_path):
    """Behind a TLS proxy the server is told its public name: that Host (and the loopback names the script adds
    on a loopback bind) is served, any other Host gets 400; the public origin's pages may POST, others may not."""
    cfg = dataclasses.replace(server_config(tmp_path / "g.sqlite"), public_origins=("https://Study.Example.org/",))
    assert PlayServer(cfg).config.public_origins == ("https://study.example.org",)  # normalised
    app = create_app(cfg, allowed_hosts=["127.0.0.1", "localhost"])
    with TestClient(app, base_url="https://study.example.org") as c:
        assert c.get("/api/menu").status_code == 200
        assert c.get("/api/menu", headers={"host": "127.0.0.1:8000"}).status_code == 200
        for host in ("evil.example", "study.example.org.evil.example", "example.org"):
            r = c.get("/api/menu", headers={"host": host})
            assert r.status_code == 400, host
            # the refusal carries the security headers too
            assert r.headers["x-frame-options"] == "DENY" and r.headers["x-content-type-options"] == "nosniff"
            assert "default-src 'self'" in r.headers["content-security-policy"]
        ok = c.post("/api/play", json={"partner": "random"}, headers={"origin": "https://study.example.org"})
        assert ok.status_code == 200, ok.text
        # the proxy talks to the server on loopback with the public Host: the page's Origin is the public one
        ok = c.post("/api/play", json={"partner": "random"},
                    headers={"origin": "https://study.example.org", "host": "127.0.0.1:8000"})
        assert ok.status_code == 200, ok.text
        for origin in ("http://study.example.org", "https://study.example.org:444", "https://evil.example"):
            r = c.post("/api/play", json={"partner": "random"}, headers={"origin": origin})
            assert r.status_code == 403, origin
    assert _games(cfg.db) == 2
    for bad in ("study.example.org", "ftp://study.example.org", "https://study.example.org/study", "https://"):
        with pytest.raises(ValueError, match="expected scheme://host"):
            PlayServer(dataclasses.replace(cfg, public_origins=(bad,)))


def test_every_response_carries_the_security_headers_and_the_favicon_is_served(client):
    for r in (client.get("/"), client.get("/nowhere"), client.post("/api/menu", json={}),
              client.get("/api/admin/games"), client.get("/static/flow.js"), client.get("/favicon.ico")):
        assert r.headers["x-frame-options"] == "DENY" and r.headers["referrer-policy"] == "no-referrer", r.url
    icon = client.get("/favicon.ico")
    assert icon.status_code == 200 and icon.headers["content-type"].startswith("image/svg+xml")
    assert icon.text.startswith("<svg") and "</svg>" in icon.text
    for page in STATIC.glob("*.html"):  # every page names it (no 404 per page load)
        assert '<link rel="icon" href="/favicon.ico"' in page.read_text(), page.name


def test_a_running_servers_database_is_backed_up_consistently_and_never_overwritten(client, tmp_path):
    """The online backup API mid-game (the server committing a tick every 25 ms): the copy is a consistent
    snapshot (its ticks a contiguous prefix of the game's), one file, checked; a later backup has it all; an
    existing file is never overwritten."""
    import sqlite3
    import sys

    from jaxcook.web.storage import StorageError, backup

    sys.path.insert(0, str(STATIC.parents[2] / "eval"))
    try:
        import backup_db
    finally:
        sys.path.pop(0)
    db = client.cfg.db
    t = client.post("/api/play", json={"partner": "random"}).json()
    g = client.server.games[t["game"]]
    with client.websocket_connect("/ws") as ws:
        hello(ws, t["token"])
        wait_until(lambda: g.step >= 5, what="5 steps")
        mid = backup(db, tmp_path / "mid.sqlite")
        play_to_end(ws)
    con = sqlite3.connect(tmp_path / "mid.sqlite")
    steps = [r[0] for r in con.execute("SELECT step FROM ticks WHERE game = ? ORDER BY step", (t["game"],))]
    status = con.execute("SELECT status FROM games WHERE id = ?", (t["game"],)).fetchone()[0]
    mode = con.execute("PRAGMA journal_mode").fetchone()[0]
    con.close()
    # (the tick counter runs one step ahead of the last committed tick)
    assert 4 <= len(steps) < 40 and steps == list(range(len(steps))) and status == "playing"
    assert mid["ticks"] == len(steps) and mid["games"] == 1 and mode == "delete"
    assert not (tmp_path / "mid.sqlite-wal").exists() and not (tmp_path / "mid.sqlite.partial").exists()
    wait_until(lambda: read_game(db, t["game"]).status == "over", what="the game's end to be committed")
    full = backup_db.main(["--db", str(db), "--out", str(tmp_path / "full.sqlite")])
    assert full["ticks"] == 40 and read_game(tmp_path / "full.sqlite", t["game"]).status == "over"
    assert len(read_game(tmp_path / "full.sqlite", t["game"])) == 40
    before = (tmp_path / "mid.sqlite").read_bytes()
    with pytest.raises(StorageError, match="mid.sqlite already exists; a backup never overwrites"):
        backup(db, tmp_path / "mid.sqlite")
    assert (tmp_path / "mid.sqlite").read_bytes() == before
    with pytest.raises(StorageError, match="nope.sqlite: no such database"):
        backup(tmp_path / "nope.sqlite", tmp_path / "x.sqlite")
    (tmp_path / "junk.sqlite").write_bytes(b"not a database" * 100)
    with pytest.raises(StorageError, match="junk.sqlite: not a usable SQLite database"):
        backup(tmp_path / "junk.sqlite", tmp_path / "y.sqlite")
    assert not (tmp_path / "y.sqlite").exists() and not (tmp_path / "y.sqlite.partial").exists()
