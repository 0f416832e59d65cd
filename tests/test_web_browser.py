"""The page in a real browser: Debian's chromium driven by Playwright (``executable_path``; never
``playwright install``), against a real uvicorn server in this process. The page loads and draws the layout;
keys move the chef; a scripted player at the keyboard cooks and serves a soup with an AI partner, and its
recorded game exports to the 2019 format and replays with no mismatch; two browsers play a human-human game;
the page recovers by itself when its server process is killed and started again; a flooding client gets a real
1008 close frame; Ctrl-C tells every player (the page, a websocket client) that the game ended before the 1012.
"""

from __future__ import annotations

import json
import signal
import sqlite3
import time
from pathlib import Path

import jax
import numpy as np
import pytest
from test_web_app import replay_mismatches
from test_web_helpers import LAYOUT, free_port, live_server, server_config, wait_until
from test_web_process import _get, start_server, stop_server
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from jaxcook.agents.scripted import greedy_action
from jaxcook.env import make_params, transition
from jaxcook.env.interop import state_from_arrays
from jaxcook.env.layouts import build_layout, layout_spec
from jaxcook.env.render import COLORS, PLAYER_COLORS
from jaxcook.env.types import Action, Event
from jaxcook.human.data import load_human_data
from jaxcook.web.codec import decode_state
from jaxcook.web.export import read_game, write_2019_pickle

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium "
                                "(apt-get install chromium); Playwright drives it, no browser download")
KEYS = {Action.NORTH: "ArrowUp", Action.SOUTH: "ArrowDown", Action.EAST: "ArrowRight", Action.WEST: "ArrowLeft",
        Action.INTERACT: "Space"}


@pytest.fixture(scope="module")
def browser():
    sync = pytest.importorskip("playwright.sync_api")
    with sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox", "--disable-gpu"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    db = tmp_path_factory.mktemp("web") / "games.sqlite"
    with live_server(server_config(db, steps=240, tick_hz=30.0, countdown_s=0.2, grace_s=5.0)) as (url, app):
        yield url, app, db


def open_page(browser, url: str, query: str):
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.errors = errors
    page.goto(f"{url}/?{query}")
    return page


def page_view(page) -> dict:
    """What the page knows (window.jaxcook), read through the devtools protocol (the page's CSP forbids eval)."""
    return page.evaluate("() => { const j = window.jaxcook; return j ? {status: j.status, step: j.step, "
                         "score: j.score, seat: j.seat, game: j.game, state: j.state, statesReceived: "
                         "j.statesReceived} : null; }")


def wait_status(page, status: str, timeout: float = 30.0) -> dict:
    """The page's view once it shows ``status``; for "playing", once its first state has arrived too (the status
    message can come a tick before the first state)."""
    def ready():
        v = page_view(page)
        return v and v["status"] == status and (status != "playing" or v["state"] is not None) and v
    return wait_until(ready, timeout=timeout, what=f"page status {status!r}")


def pixel(page, x: float, y: float) -> list[int]:
    """The canvas colour at (x, y) in tile units (device pixels scale with devicePixelRatio)."""
    return page.evaluate("([x, y]) => { const c = document.getElementById('kitchen'); const t = c.width / "
                         "window.jaxcook.welcome.layout.grid[0].length; return Array.from(c.getContext('2d')"
                         ".getImageData(Math.round(x * t), Math.round(y * t), 1, 1).data.slice(0, 3)); }", [x, y])


def close(a, b, tol=6) -> bool:
    return all(abs(int(u) - int(v)) <= tol for u, v in zip(a, b))


def test_the_page_loads_and_draws_the_kitchen(browser, site):
    url, _, _ = site
    page = open_page(browser, url, "partner=random&autostart=1")
    try:
        v = wait_status(page, "playing")
        assert v["seat"] == 0 and v["state"] is not None
        assert page.evaluate("() => document.getElementById('kitchen').clientWidth") % 5 == 0  # 5 whole tiles
        # tiles in render.py's palette: counters, a dispenser crate, the serving mat, the floor
        assert close(pixel(page, 0.5, 2.5), COLORS["counter"])  # (0, 2) is a counter
        assert close(pixel(page, 0.2, 1.2), COLORS["crate_inner"]) or close(pixel(page, 0.2, 1.2), COLORS["crate"])
        assert close(pixel(page, 3.2, 3.2), COLORS["serving_mat"])  # S at (3, 3)
        players = {tuple(p[:2]) for p in v["state"]["p"]}
        floor = next((x, y) for x, y in [(1, 1), (2, 1), (3, 1), (1, 2), (2, 2), (3, 2)] if (x, y) not in players)
        assert close(pixel(page, floor[0] + 0.5, floor[1] + 0.5), COLORS["floor"])
        # the chef of seat 0 stands where the state says, drawn in player 0's colour (left of its hat)
        x, y = v["state"]["p"][0][:2]
        body = pixel(page, x + 0.5 - 0.27, y + 0.5)
        assert close(body, PLAYER_COLORS[0], tol=40), body
        assert page.evaluate("() => document.getElementById('status').textContent") == "playing"
        assert page.errors == []
    finally:
        page.close()


def test_key_presses_move_the_chef(browser, site):
    url, app, _ = site
    page = open_page(browser, url, "partner=random&autostart=1")
    try:
        v = wait_status(page, "playing")
        start = v["state"]["p"][0]
        assert start[:2] == [1, 2]  # cramped_room's start cell of player 0
        def press_until(key, done, what):
            for _ in range(30):  # the random partner may stand in the way for a tick or two
                page.keyboard.press(key)
                try:
                    return wait_until(lambda: (s := page_view(page)) and done(s["state"]["p"][0]) and s,
                                      timeout=0.3, what=what)
                except AssertionError:
                    continue
            raise AssertionError(f"{what}: never happened")

        v = press_until("ArrowRight", lambda me: me[:2] == [2, 2], "the chef to move east to (2, 2)")
        assert v["state"]["p"][0][2] == Action.EAST
        press_until("KeyW", lambda me: me[2] == Action.NORTH, "the chef to face north (WASD)")
        game = app.state.server.games[v["game"]]
        assert game.status == "playing"
    finally:
        page.close()


def test_a_scripted_player_at_the_keyboard_cooks_and_serves_a_soup(browser, site, tmp_path):
    """The chef is driven by real key presses only: the scripted cook's choice for seat 0, read off the page's
    state each tick. It must take onions, fill the pot and deliver a soup itself (an AI partner, an
    untrained PPO network, plays the other seat)."""
    url, app, db = site
    params = make_params(LAYOUT)
    terrain = np.asarray(build_layout(layout_spec(LAYOUT)).terrain)
    greedy = jax.jit(greedy_action, static_argnums=1)
    warm = state_from_arrays(decode_state({"p": [[1, 2, 0, 0, 0, 0], [3, 1, 0, 0, 0, 0]], "o": []}, terrain))
    greedy(warm, 0, params).block_until_ready()
    page = open_page(browser, url, "partner=ppo&autostart=1")
    try:
        v = wait_status(page, "playing")
        gid = v["game"]
        last_step, deadline = -1, time.time() + 60
        while time.time() < deadline:
            v = page_view(page)
            if v["status"] != "playing" or v["score"] >= 20:
                break
            if v["step"] == last_step:
                time.sleep(0.005)
                continue
            last_step = v["step"]
            a = int(greedy(state_from_arrays(decode_state(v["state"], terrain)), 0, params))
            if a in KEYS:
                page.keyboard.press(KEYS[a])
        assert v["score"] >= 20, f"no soup served by step {v['step']}"
        wait_status(page, "over", timeout=30)
        assert page.evaluate("() => document.getElementById('overlay-title').textContent").startswith("Game over")
    finally:
        page.close()
    g = read_game(db, gid)
    assert g.seats == ("human", "ppo") and len(g) == 240 and g.status == "over"
    # replay the recorded actions: seat 0 itself took onions, potted them and delivered the soup
    states = [state_from_arrays(decode_state(t, terrain, i)) for i, t in enumerate(g.states)]
    events = np.zeros((2, len(Event)), np.int64)
    step = jax.jit(transition)
    for s, a in zip(states, g.actions):
        _, info = step(s, a, params)
        events += np.asarray(info.events)
    assert events[0, Event.ONION_PICKUP] >= 3 and events[0, Event.POTTING_ONION] >= 3
    assert events[0, Event.SOUP_PICKUP] >= 1 and events[0, Event.SOUP_DELIVERY] >= 1
    assert g.sparse[:, 0].sum() >= 20
    # what was sent as keys is what the server recorded as seat 0's moves (no queue: at most one per tick)
    assert (g.actions[:, 0] != Action.STAY).sum() >= 30
    # exported in the 2019 format: the human-data loader reads it and it replays with no mismatch
    write_2019_pickle(db, tmp_path / "export", "train", games=[gid])
    data = load_human_data("train", data_dir=tmp_path / "export", cache_dir=tmp_path / "cache")
    assert data.report["rows"] == 240
    assert replay_mismatches(tmp_path / "export", tmp_path / "cache") == (240, 0)


def test_two_browsers_play_a_human_human_game(browser, site):
    url, app, db = site
    ctx0, ctx1 = browser.new_context(), browser.new_context()  # two people: separate sessions
    try:
        p0, p1 = ctx0.new_page(), ctx1.new_page()
        p0.goto(f"{url}/?partner=human&autostart=1")
        wait_status(p0, "waiting")
        assert "Waiting for another player" in p0.evaluate("() => document.getElementById('overlay-title')"
                                                           ".textContent")
        p1.goto(f"{url}/?partner=human&autostart=1")
        v0, v1 = wait_status(p0, "playing"), wait_status(p1, "playing")
        assert v0["game"] == v1["game"] and (v0["seat"], v1["seat"]) == (0, 1)
        p0.keyboard.press("ArrowRight")
        p1.keyboard.press("ArrowDown")  # player 1 starts at (3, 1): south is floor
        wait_until(lambda: page_view(p1)["state"]["p"][0][:2] == [2, 2], timeout=5, what="seat 0's move, seen by 1")
        wait_until(lambda: page_view(p0)["state"]["p"][1][:2] == [3, 2], timeout=5, what="seat 1's move, seen by 0")
        gid = v0["game"]
        game = app.state.server.games[gid]
        assert None not in game.participants and game.participants[0] != game.participants[1]
    finally:
        ctx0.close()
        ctx1.close()
    g = read_game(db, gid)
    assert Action.EAST in g.actions[:, 0].tolist() and Action.SOUTH in g.actions[:, 1].tolist()
    assert json.loads(g.states[0])["p"][0][:2] == [1, 2]


def _overlay(page) -> tuple[str, str, bool]:
    return page.evaluate("() => [document.getElementById('overlay-title').textContent, document.getElementById("
                         "'overlay-text').textContent, !document.getElementById('overlay-actions').hidden]")


def _flood(port: int) -> None:
    """A client floods its game: the refusals it earned, then a real close frame with 1008 (a dropped socket,
    1006, is what a browser reads as a network drop and reconnects after)."""
    play = _get(f"http://127.0.0.1:{port}/api/play", json.dumps({"partner": "random"}).encode())
    with connect(f"ws://127.0.0.1:{port}/ws") as ws:
        ws.send(json.dumps({"type": "hello", "token": play["token"]}))
        assert json.loads(ws.recv(timeout=10))["type"] == "welcome"
        try:
            for _ in range(300):
                ws.send('{"type":"key","action":2}')
        except ConnectionClosed:  # a busy machine: the server read enough of them and closed before the last sent
            pass
        errors = []
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                m = json.loads(ws.recv(timeout=10))
                if m["type"] == "error":
                    errors.append(m["code"])
    assert closed.value.rcvd is not None, "closed without a close frame (1006)"
    assert closed.value.rcvd.code == 1008 and "too many refused messages" in closed.value.rcvd.reason
    assert errors[:3] == ["rate_limited"] * 3


def test_the_page_recovers_by_itself_when_the_server_is_killed_and_started_again(browser, tmp_path):
    """SIGKILL mid-game, then a new server on the same port and database: the page stops reconnecting by itself
    (the new server does not know the old game's token), says the game ended, and its *Play again* works the
    first time, as does *Play* on a page reloaded with the old token. A flood is closed with 1008. Ctrl-C then
    ends the games with the final "over" (committed first) before the 1012 close frame: the page says why, and so
    does a websocket client's last message."""
    port, db = free_port(), tmp_path / "games.sqlite"
    args = ("--tick-hz", "30", "--seconds", "60", "--countdown", "0.2", "--grace", "30")
    proc, url = start_server(port, db, *args)
    page = None
    try:
        page = open_page(browser, url, "partner=random&autostart=1")
        first = wait_status(page, "playing")["game"]
        stale = page.evaluate("() => sessionStorage.getItem('jaxcook-token')")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        wait_status(page, "reconnecting", timeout=10)
        proc, _ = start_server(port, db, *args)
        wait_status(page, "aborted", timeout=60)  # nobody reloaded
        title, text, actions = _overlay(page)
        assert title == "Game ended" and "restarted" in text and actions
        page.click("#again")
        v = wait_status(page, "playing", timeout=30)
        assert v["game"] != first and page.text_content("#menu-error") == ""
        # a page reloaded with the killed server's token still in its tab: its first Play works too
        page.evaluate("(t) => sessionStorage.setItem('jaxcook-token', t)", stale)
        page.goto(f"{url}/?partner=random")
        wait_until(lambda: page.evaluate("() => Boolean(window.jaxcook && window.jaxcook.menu)"), what="the menu")
        page.click("#play")
        v = wait_status(page, "playing", timeout=30)
        assert page.text_content("#menu-error") == "" and page.evaluate(
            "() => sessionStorage.getItem('jaxcook-token')") not in (stale, None)
        assert page.errors == []
        _flood(port)
        play = _get(f"{url}/api/play", json.dumps({"partner": "random"}).encode())
        msgs = []
        with connect(f"ws://127.0.0.1:{port}/ws") as ws:
            ws.send(json.dumps({"type": "hello", "token": play["token"]}))
            while not any(m.get("step", 0) >= 5 for m in msgs):
                msgs.append(json.loads(ws.recv(timeout=10)))
            proc.send_signal(signal.SIGINT)  # Ctrl-C
            with pytest.raises(ConnectionClosed) as closed:
                while True:
                    msgs.append(json.loads(ws.recv(timeout=10)))
        assert msgs[-1]["type"] == "over" and (msgs[-1]["status"], msgs[-1]["reason"]) == ("aborted", "server stopped")
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1012  # a real close frame, after the over
        wait_status(page, "aborted", timeout=30)  # the page is told why its game ended
        title, text, _ = _overlay(page)
        assert title == "Game ended" and text == "(server stopped)"
        assert page.evaluate("() => window.jaxcook.over && window.jaxcook.over.reason") == "server stopped"
        proc.wait(timeout=30)  # it stops by itself (uvicorn passes the interrupt on)
        con = sqlite3.connect(db)
        row = con.execute("SELECT status, end_reason, steps FROM games WHERE id = ?", (play["game"],)).fetchone()
        con.close()
        assert row[:2] == ("aborted", "server stopped") and row[2] == msgs[-1]["steps"] >= 5
    finally:
        if page is not None:
            page.close()
        stop_server(proc, signal.SIGKILL)
