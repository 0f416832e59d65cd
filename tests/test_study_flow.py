"""The study flow on the play server, through its HTTP API and websocket (as the page drives it): the whole
protocol for one participant, counterbalancing with dropouts, interrupted games replayed then skipped, a
restarted server resuming everyone, bad and forged requests refused with nothing changed, the admin view and
its exports behind the token, and no participant reaching another's data."""

from __future__ import annotations

import asyncio
import csv
import io
import json
import sqlite3
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from study_helpers import ADMIN, Person, study_client, write_study

from jaxcook.archetypes.coop import read_coop
from jaxcook.env import transition
from jaxcook.env.types import Action
from jaxcook.study.assignment import williams_square
from jaxcook.study.config import load_study
from jaxcook.study.profiles import archetype_weights, participant_play, profile_rows, study_coop, style_clusters
from jaxcook.study.store import game_rows, participant_table
from jaxcook.styles.features import RAW_FEATURES, C
from jaxcook.web.codec import decode_states
from jaxcook.web.export import read_game

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")
ADMIN_H = {"authorization": f"Bearer {ADMIN}"}


def db_rows(db, sql, args=()):
    con = sqlite3.connect(db)
    try:
        return con.execute(sql, args).fetchall()
    finally:
        con.close()


def test_one_participant_through_the_whole_study(tmp_path):
    with study_client(tmp_path) as c:
        p = Person(c)
        r = p.consent(external_id="PROLIFIC_abc123")
        assert r.status_code == 200 and p.state["kind"] == "instructions" and p.state["stage"] == 1
        assert "AA" not in json.dumps(p.state)  # labels only, never agent names
        p.through(ratings=(4, 3, 5, 1))
        assert p.state["completion"] == {"code": "DONE123", "url": None}
        row = c.flow.participants[1].row if 1 in c.flow.participants else None
        study = c.study
        db = c.flow.server.config.db
    # everything is in the database: four games in the participant's row's order, the answers beside them
    rows = game_rows(db, study)
    order = [study.agent_names[i] for i in williams_square(4)[row]]
    assert [r["agent"] for r in rows] == order and [r["position"] for r in rows] == [1, 2, 3, 4]
    assert [r["cooperative"] for r in rows] == [4, 3, 5, 1] and all(r["factors"] == "it helped" for r in rows)
    assert all(r["steps"] == 12 for r in rows) and [r["label"] for r in rows] == [study.labels[a] for a in order]
    (part,) = participant_table(db, study)
    assert part["status"] == "completed" and part["games"] == 4 and part["external_id"] == "PROLIFIC_abc123"
    assert part["experience"] == "Beginner" and part["stage_kind"] == "debrief"
    # practice is not recorded (the file's default), the study's games are, each with its ticks
    assert db_rows(db, "SELECT COUNT(*) FROM games")[0][0] == 4
    assert db_rows(db, "SELECT COUNT(*) FROM ticks")[0][0] == 4 * 12


def test_nothing_is_stored_before_consent_and_bad_requests_change_nothing(tmp_path):
    with study_client(tmp_path) as c:
        db = c.flow.server.config.db
        for body, status in [({"consent": False}, 400), ({}, 400), ({"consent": True, "x": 1}, 400),
                             ({"consent": True, "external_id": "../etc/passwd"}, 400), ([1, 2], 400)]:
            r = c.post("/api/study/consent", json=body)
            assert r.status_code == status, (body, r.text)
        json_type = {"content-type": "application/json"}
        assert c.post("/api/study/consent", content=b"{not json", headers=json_type).status_code == 400
        assert c.post("/api/study/consent", content=b"x" * 70_000, headers=json_type).status_code == 413
        assert db_rows(db, "SELECT COUNT(*) FROM participants")[0][0] == 0
        assert c.get("/api/study/state").status_code == 401
        assert c.get("/api/study/state", headers={"authorization": "Bearer forged"}).status_code == 401

        p = Person(c)
        p.consent()
        snapshot = lambda: (db_rows(db, "SELECT stage, status FROM study_participants"),  # noqa: E731
                            db_rows(db, "SELECT COUNT(*) FROM study_answers"))
        before = snapshot()
        refused = [
            (p.post("next", stage=0), 409, "stale request"),                 # a replayed consent-time request
            (p.post("next", stage="1"), 400, "stage: expected an integer"),
            (p.post("answers", answers={"cooperative": 3}), 409, "no questions at the instructions stage"),
            (p.post("game"), 409, "no game at the instructions stage"),
            (p.post("fly"), 404, "unknown action"),
            (p.post("next", extra=1), 400, "unknown field"),
        ]
        for r, status, text in refused:
            assert r.status_code == status and text in r.json()["error"], r.text
        assert snapshot() == before
        p.ok("next")
        assert p.post("next").status_code == 409  # practice: min_games not played yet
        p.play("practice")
        p.wait_moved()
        p.ok("next")
        p.play("game")
        assert p.wait_moved()["kind"] == "game_questions"
        before = snapshot()
        for answers, text in [({"cooperative": 6, "factors": ""}, "outside the scale"),
                              ({"cooperative": 0}, "outside the scale"), ({"factors": "x"}, "an answer is required"),
                              ({"cooperative": "4", "nope": 1}, "unknown question"),
                              ({"cooperative": True}, "whole number"), ({"cooperative": 3, "factors": "x" * 501},
                                                                        "at most 500")]:
            r = p.post("answers", answers=answers)
            assert r.status_code == 400 and text in r.json()["error"], (answers, r.text)
        assert snapshot() == before
        assert p.answers(5).status_code == 200
        assert p.post("answers", stage=p.state["stage"] - 1, answers={"cooperative": 1}).status_code == 409
        assert db_rows(db, "SELECT value FROM study_answers WHERE question = 'cooperative'") == [("5",)]


def test_counterbalancing_stays_balanced_when_people_drop_out(tmp_path):
    with study_client(tmp_path, drop_minutes=1.0, extra=RECRUITING) as c:
        now = [1000.0]
        c.flow.clock = lambda: now[0]
        people = [Person(c) for _ in range(4)]
        for q in people:
            assert q.consent().status_code == 200
        rows = sorted(c.flow.participants[int(pid)].row for pid in c.flow.participants)
        assert rows == [0, 1, 2, 3]  # one per row of the 4x4 Williams square
        late = Person(c)
        r = late.consent()
        assert r.status_code == 503 and r.json()["wait"] is True  # every row busy (max_lead 1): wait
        # the person on row 2 goes away; after drop_after_minutes their row is free again, their token ends
        gone = next(q for q in people if c.flow.participants[_pid(c, q)].row == 2)
        for q in people:
            if q is not gone:
                q.refresh()
        now[0] += 61.0
        for q in people:
            if q is not gone:
                c.flow.participants[_pid(c, q)].seen = now[0]
        assert late.consent().status_code == 200
        assert c.flow.participants[_pid(c, late)].row == 2
        r = c.get("/api/study/state", headers=gone.auth)
        assert r.status_code == 410 and "expired" in r.json()["error"]
        # the person who timed out is shown their outcome's code (the recruiting service's "timed out")
        assert (r.json()["state"]["outcome"], r.json()["state"]["completion"]["code"]) == ("timed_out", "TIMEDOUT")
        progress = c.get("/api/study/admin/progress", headers={"authorization": f"Bearer {ADMIN}"}).json()
        assert [r["in_progress"] for r in progress["rows"]] == [1, 1, 1, 1]
        assert sorted(p["status"] for p in progress["participants"]) == ["dropped"] + ["in_progress"] * 4
        assert sorted(str(p["outcome"]) for p in progress["participants"]) == ["None"] * 4 + ["timed_out"]


def _pid(c, person) -> int:
    from jaxcook.web.storage import token_digest

    return c.flow.by_token[token_digest(person.token)]


def _to_first_game(p: Person) -> None:
    p.consent()
    p.ok("next")
    p.play("practice")
    p.wait_moved()
    p.ok("next")
    assert p.state["kind"] == "game"


def test_an_interrupted_game_is_played_again_then_skipped(tmp_path):
    with study_client(tmp_path, steps=400, grace=1.0, max_attempts=2) as c:
        p = Person(c)
        _to_first_game(p)
        stage = p.state["stage"]
        p.play("game", until="state")  # the connection drops after the first state: paused, then ended
        st = p.wait_moved()
        assert st["stage"] == stage and st["interrupted"] == 1 and st["attempt"] == 1 and st["game"] is None
        p.play("game", until="state")  # the second attempt, interrupted too: max_attempts reached, skipped
        st = p.wait_moved()
        assert st["stage"] == stage + 2 and st["kind"] == "game" and st["position"] == 2
        db = c.flow.server.config.db
        assert db_rows(db, "SELECT stage, attempt, status FROM study_games ORDER BY game") == [
            (stage, 1, "interrupted"), (stage, 2, "interrupted")]
        assert db_rows(db, "SELECT status, end_reason FROM games")[0] == ("aborted", "disconnected")


def test_skip_policy_goes_on_after_one_interruption(tmp_path, monkeypatch):
    """The interruption's mark and the move past the game are seen together: with a slow database (the move's
    write 0.5 s after the mark) a poll in between waits for the move instead of showing the mark alone."""
    with study_client(tmp_path, steps=400, grace=1.0, interrupted="skip") as c:
        p = Person(c)
        _to_first_game(p)
        advance = c.flow._advance

        async def slow_advance(participant, stage):
            await asyncio.sleep(0.5)
            await advance(participant, stage)

        monkeypatch.setattr(c.flow, "_advance", slow_advance)
        stage = p.state["stage"]
        p.play("game", until="state")
        st = p.wait_moved()
        assert st["stage"] == stage + 2 and st["interrupted"] == 0  # the next stage's count


def test_a_restarted_server_resumes_every_participant(tmp_path):
    db = tmp_path / "study.sqlite"
    with study_client(tmp_path, db=db, steps=400) as c:
        a, b = Person(c), Person(c)
        _to_first_game(a)
        b.consent()
        b.ok("next")
        a.play("game", until="state")  # a is mid-game when the server stops
        a_stage, b_stage = a.state["stage"], b.state["stage"]
    with study_client(tmp_path, db=db, steps=400) as c:  # the same database, a new server process state
        a2, b2 = Person(c, a.token), Person(c, b.token)
        st = a2.refresh()
        assert st["stage"] == a_stage and st["kind"] == "game" and st["interrupted"] == 1 and st["game"] is None
        assert b2.refresh()["stage"] == b_stage
        assert db_rows(db, "SELECT status FROM study_games") == [("interrupted",)]
        a2.play("game", until="state")  # played again on the restarted server
        assert a2.refresh()["attempt"] == 2


def test_the_admin_view_needs_the_token_and_no_participant_sees_another(tmp_path):
    with study_client(tmp_path) as c:
        a, b = Person(c), Person(c)
        a.through(ratings=(2, 2, 2, 2))
        b.consent()
        for path in ("/study/admin", "/api/study/admin/progress", "/api/study/admin/games.csv",
                     "/api/study/admin/participants.csv", "/api/study/admin/human_data.pickle"):
            assert c.get(path).status_code == 403, path
            assert c.get(path, headers=b.auth).status_code == 403, path
            assert c.get(path, headers={"authorization": "Bearer wrong-token-wrong-token"}).status_code == 403
        progress = c.get("/api/study/admin/progress", headers=ADMIN_H).json()
        assert sum(progress["per_agent"].values()) == 4 and progress["rows"][c.flow.participants[1].row][
            "completed"] == 1
        games = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/games.csv", headers=ADMIN_H).text)))
        assert len(games) == 4 and {g["cooperative"] for g in games} == {"2"}
        people = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/participants.csv", headers=ADMIN_H).text)))
        assert [p["status"] for p in people] == ["completed", "in_progress"]
        pickle_bytes = c.get("/api/study/admin/human_data.pickle", headers=ADMIN_H)
        assert pickle_bytes.status_code == 200 and len(pickle_bytes.content) > 1000
        # a participant sees only their own state; nobody but the admin gets a study game's replay
        assert b.refresh()["stage"] == 1 and "completion" not in b.state
        gid = int(games[0]["game"])
        assert c.get(f"/api/games/{gid}/replay", headers=b.auth).status_code == 403
        assert c.get(f"/api/games/{gid}/replay", headers=ADMIN_H).status_code == 200
        # the play page's own API is off: participants play only what the flow starts
        assert c.post("/api/play", json={"partner": "Noise"}).status_code == 403


def test_the_study_file_is_checked_before_the_server_starts(tmp_path):
    from jaxcook.study.config import StudyError

    path = write_study(tmp_path)
    text = path.read_text()
    path.write_text(text.replace('interrupted = "replay"', 'interrupted = "later"'))
    with pytest.raises(StudyError, match=r"game.interrupted: 'later'"):
        load_study(path)
    path.write_text(text.replace("grace_seconds = 1.0", "grace_seconds = -3"))
    with pytest.raises(StudyError, match=r"game.grace_seconds"):
        load_study(path)


def test_two_participants_are_paired_for_the_game_with_a_person(tmp_path):
    """An agent with source "human": its game pairs two participants who reach it (the first waits)."""
    import threading

    with study_client(tmp_path, fourth="human") as c:
        assert c.study.agent("Noise").kind == "human"
        a, b = Person(c), Person(c)
        for q in (a, b):
            q.consent()
            q.ok("next")
            q.play("practice")
            q.wait_moved()
            q.ok("next")

        def to_person_game(q):
            while c.study.agent(q.state["label"] and _agent_of(c, q)).kind != "human":
                q.play("game")
                q.wait_moved()
                assert q.answers(3).status_code == 200

        to_person_game(a)
        st = a.ok("game")  # the first to arrive waits in the lobby, connected (its page shows "waiting")
        assert st["with_person"] is True and st["game"] is not None
        done = []
        threads = [threading.Thread(target=lambda: done.append(a.play("game", keys=lambda step: Action.INTERACT)))]
        threads[0].start()
        to_person_game(b)
        assert b.ok("game")["game"]["id"] == st["game"]["id"]  # the second joins that game
        threads.append(threading.Thread(target=lambda: done.append(b.play("game"))))
        threads[1].start()
        for t in threads:
            t.join(timeout=60)
        assert len(done) == 2 and all(m[-1]["type"] == "over" and m[-1]["status"] == "over" for m in done)
        for q in (a, b):
            assert q.wait_moved()["kind"] == "game_questions"
        db = c.flow.server.config.db
        gid = st["game"]["id"]
        assert db_rows(db, "SELECT seat0, seat1, participant0, participant1 FROM games WHERE id = ?", (gid,)) == [
            ("human", "human", 1, 2)]
        assert db_rows(db, "SELECT participant, agent, status FROM study_games WHERE game = ? ORDER BY participant",
                       (gid,)) == [(1, "Noise", "over"), (2, "Noise", "over")]
    # the game counts for both participants, each at their own seat (only the first pressed keys in it)
    plays = participant_play(db, c.study, completed_only=False)
    assert [p.participant for p in plays] == [1, 2] and all(gid in p.games for p in plays)
    for play in plays:
        assert play.counts[C["button"]] == np.sum(_seat_actions(db, play) != Action.STAY)
    assert plays[0].counts[C["interact"]] > 0 and plays[1].counts[C["button"]] == 0


def _agent_of(c, q) -> str:
    return next(a.name for a in c.study.agents if a.label == q.state["label"])


def _seat_actions(db, play) -> np.ndarray:
    """int [steps]: the participant's recorded actions at their seat over their games (the ticks table)."""
    out = []
    for g in play.games:
        ((p0, p1),) = db_rows(db, "SELECT participant0, participant1 FROM games WHERE id = ?", (g,))
        col = "action0" if p0 == play.participant else "action1"
        assert play.participant in (p0, p1)
        out += [a for (a,) in db_rows(db, f"SELECT {col} FROM ticks WHERE game = ? ORDER BY step", (g,))]
    return np.asarray(out)


def _scan_events(db, game_id: int, seat: int) -> np.ndarray:
    """The game replayed step by step from its first recorded state (lax.scan of the transition): the final
    state's event counters of one seat (not the segment sums the profiles use)."""
    game = read_game(db, game_id)
    s0 = jax.tree.map(lambda x: x[0], decode_states(game.states[:1], game.terrain))
    params = game.params

    def step(s, a):
        return transition(s, a, params)[0], None

    final, _ = jax.lax.scan(step, s0, jnp.asarray(game.actions))
    return np.asarray(final.event_counts[seat], np.float32)


def test_each_participants_play_is_read_from_their_seat_of_their_recorded_games(tmp_path):
    """Item 4: archetype weights and style cluster per participant from the database: one who never pressed a
    key, one who pressed one on every state (the scripted partner in their games does things at its seat)."""
    with study_client(tmp_path, steps=12) as c:
        Person(c).through()
        Person(c).through(keys=lambda step: (0, 1, 2, 3, 5)[step % 5])  # moves and INTERACT, never STAY
        db, study = c.flow.server.config.db, c.study
    plays = participant_play(db, study)
    assert [p.participant for p in plays] == [1, 2] and all(len(p.games) == 4 and p.steps == 48 for p in plays)
    idle, busy = plays
    steps, button = C["steps"], C["button"]
    assert idle.counts[steps] == 48 and idle.counts[button] == 0 and not idle.features.any()
    assert not idle.events.any()  # the partner's deliveries are not the participant's
    recorded = _seat_actions(db, busy)
    assert busy.counts[steps] == 48 and busy.counts[button] == np.sum(recorded != Action.STAY) > 0
    # the fifth alignment feature: STAY actions (the busy one stood only where no key had arrived yet: each game's
    # first step, and more on a loaded machine)
    assert idle.stays == 48 and busy.stays == np.sum(recorded == Action.STAY) < 12
    assert busy.counts[C["interact"]] == np.sum(recorded == Action.INTERACT)
    # the events agree with a step-by-step replay of every game at the participant's seat
    for play in plays:
        total = np.zeros_like(play.events)
        for g in play.games:
            ((p0,),) = db_rows(db, "SELECT participant0 FROM games WHERE id = ?", (g,))
            total += _scan_events(db, g, 0 if p0 == play.participant else 1)
        np.testing.assert_array_equal(play.events, total)
    # the weights: the AA agent's alignment on the archetypes of the study's AA agent
    coop = read_coop(study_coop(study, "AA"))
    w = archetype_weights(plays, coop["archetypes"], coop["horizon"], coop["features"])
    assert w.shape == (2, coop["archetypes"].shape[0]) and np.allclose(w.sum(1), 1.0) and (w >= 0).all()
    # with the STAY counts, the one who stood still all game is the human archetype's, the busy one is not
    human = np.concatenate([coop["archetypes"], [[0.5, 1.0, 0.0, 0.0]]])
    k = len(human)
    w5 = archetype_weights(plays, human, coop["horizon"], coop["features"], stays=[5.0] * (k - 1) + [200.0])
    assert w5[0, -1] > 0.99 and w5[1, -1] < 0.5
    assert study_coop(study, "Cook") is None  # not an AA agent
    # the style cluster under a clustering by activity alone: centre 0 (no presses) and centre 1e-3
    norm = {"layouts": [study.game.layout], "features": list(RAW_FEATURES),
            "lo": [[0.0] * len(RAW_FEATURES)], "hi": [[1.0] * len(RAW_FEATURES)]}
    (tmp_path / "clusters.json").write_text(json.dumps({"normalizer": norm, "assign": {
        "features": ["activity"], "mean": [0.0], "components": [[1.0]], "centers": [[0.0], [1e-3]]}}))
    clusters, dist = style_clusters(plays, tmp_path)
    assert clusters.tolist() == [0, 1] and dist[1] == pytest.approx(np.sum(recorded != Action.STAY) / 48 - 1e-3)
    rows = profile_rows(plays, w, clusters)
    assert [r["cluster"] for r in rows] == [0, 1] and rows[1]["steps"] == 48 and rows[0]["soups_delivered"] == 0
    with pytest.raises(FileNotFoundError, match="clusters.json"):
        style_clusters(plays, tmp_path / "nowhere")


def test_a_study_server_serves_nothing_that_names_an_agent_to_anyone_but_the_admin(tmp_path):
    """Every route of the study's server, for a participant and for nobody in particular, and the game's own
    websocket: no agent name, source, kind or description; only the admin's routes name them."""
    import re

    from starlette.routing import Mount, Route

    with study_client(tmp_path) as c:
        a, b = Person(c), Person(c)
        _to_first_game(a)
        a.play("game")
        a.wait_moved()
        b.consent()
        server = c.flow.server
        gid = next(iter(db_rows(server.config.db, "SELECT id FROM games")))[0]
        secrets_ = {a_.name for a_ in c.study.agents} | {"__practice__"}
        secrets_ |= {p.description for p in server.partners.values()} | {p.source for p in server.partners.values()}
        secrets_ |= {a_.spec for a_ in c.study.agents}
        kinds = {f'"{p.kind}"' for p in server.partners.values()}

        info = c.study.public()  # the researcher's own words, for everyone ("Cook soups." is no agent's name)
        words = [info["title"], *info["texts"].values(), *(q["text"] for q in info["game_questions"]),
                 *(q["text"] for q in info["final_questions"])]

        def leaks(text: str) -> list[str]:
            text = re.sub(r"[A-Za-z0-9_-]{32}", "<token>", text)  # session tokens are random letters
            for w in words:
                text = text.replace(json.dumps(w)[1:-1], "<text>")
            found = [s for s in secrets_ if s and re.search(rf"(?<![A-Za-z0-9]){re.escape(s)}(?![A-Za-z0-9])", text)]
            return found + [k for k in kinds if k in text]

        seen = 0
        for route in c.app.routes:
            if isinstance(route, Mount):
                continue
            if not isinstance(route, Route):
                continue
            paths = [route.path.replace("{gid:int}", str(gid))]
            if "{action:str}" in route.path:
                paths = [route.path.replace("{action:str}", x) for x in ("next", "practice", "game", "answers", "fly")]
            for path in paths:
                for method in sorted(route.methods - {"HEAD"}):
                    for who in (a, b, None):
                        headers = who.auth if who else {}
                        body = {"stage": who.state["stage"]} if who and who.state else {}
                        r = c.request(method, path, headers=headers, json=body if method == "POST" else None)
                        seen += 1
                        if path.startswith(("/api/study/admin", "/api/admin", "/study/admin", "/api/games/")) or \
                                path == "/admin":
                            assert r.status_code == 403, (method, path, r.status_code)
                        assert not leaks(r.text), (method, path, leaks(r.text))
        assert seen > 40
        assert c.get("/api/menu").status_code == 404  # the play page's menu lists every partner: not here
        assert c.get("/").status_code in (200, 303) and "partner" not in c.get("/api/study").json()["texts"]
        # the game's own messages (welcome, states, over) name the partner by its label only
        a.refresh()
        assert a.answers(3).status_code == 200
        st = a.ok("game")
        with c.websocket_connect("/ws") as ws:
            ws.send_text(json.dumps({"type": "hello", "token": st["game"]["token"]}))
            texts = []
            while True:
                texts.append(ws.receive_text())
                if json.loads(texts[-1])["type"] == "over":
                    break
        assert not leaks("\n".join(texts)) and st["label"] in texts[0]
        # the admin's view does name them (so the check above can see a name when there is one)
        assert leaks(c.get("/api/study/admin/progress", headers=ADMIN_H).text)


def test_the_exports_mark_or_leave_out_the_games_of_participants_still_in_progress(tmp_path):
    import pickle

    with study_client(tmp_path) as c:
        done, busy = Person(c), Person(c)
        done.through()
        _to_first_game(busy)
        busy.play("game")
        busy.wait_moved()  # one finished game, not finished with the study
        rows = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/games.csv", headers=ADMIN_H).text)))
        assert len(rows) == 5
        assert sorted(r["participant_status"] for r in rows) == ["completed"] * 4 + ["in_progress"]
        only = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/games.csv?completed_only=1",
                                                     headers=ADMIN_H).text)))
        assert len(only) == 4 and {r["participant"] for r in only} == {"1"}
        df = pickle.loads(c.get("/api/study/admin/human_data.pickle", headers=ADMIN_H).content)
        by_game = df.groupby("game_id")["participant0_status"].first().to_dict()
        assert sorted(by_game.values()) == ["completed"] * 4 + ["in_progress"]
        assert df["participant1_status"].isna().all()  # an agent's seat
        df = pickle.loads(c.get("/api/study/admin/human_data.pickle?completed_only=1", headers=ADMIN_H).content)
        assert df["game_id"].nunique() == 4 and set(df["participant0_status"]) == {"completed"}
        assert c.get("/api/study/admin/games.csv?completed_only=yes", headers=ADMIN_H).status_code == 400


RECRUITING = """
[recruiting]
id_param = "PID"
params = ["STUDY", "SESS"]

[completion.declined]
code = "NOCONSENT"
redirect_url = "https://recruit.example/return?cc={code}&p={participant}"
text = "No problem: nothing was kept."

[completion.timed_out]
code = "TIMEDOUT"
"""


def test_recruiting_parameters_are_kept_per_participant_and_declining_stores_nothing(tmp_path):
    with study_client(tmp_path, extra=RECRUITING) as c:
        db = c.flow.server.config.db
        assert c.get("/api/study").json()["recruiting"] == {"id_param": "PID", "params": ["STUDY", "SESS"]}
        tables = ("participants", "sessions", "events", "games", "study_participants", "study_answers")
        empty = {t: 0 for t in tables}
        count = lambda: {t: db_rows(db, f"SELECT COUNT(*) FROM {t}")[0][0] for t in tables}  # noqa: E731
        r = c.post("/api/study/decline", json={"external_id": "P-42", "params": {"STUDY": "s1"}})
        assert r.status_code == 200, r.text
        assert r.json() == {"kind": "ended", "outcome": "declined", "text": "No problem: nothing was kept.",
                            "completion": {"code": "NOCONSENT", "url": "https://recruit.example/return?cc=NOCONSENT&p=P-42"}}
        assert count() == empty  # nothing stored for a person who declines, not even their id
        for body, text in [({"consent": True, "params": {"STUDY_ID": "s1"}}, "unknown parameter(s) ['STUDY_ID']"),
                           ({"consent": True, "params": {"STUDY": "a b"}}, "params.STUDY: 1-64 letters"),
                           ({"consent": True, "params": ["STUDY"]}, "params: expected an object"),
                           ({"consent": True, "external_id": "x\n"}, "external_id: 1-64")]:
            r = c.post("/api/study/consent", json=body)
            assert r.status_code == 400 and text in r.json()["error"], r.text
        assert count() == empty
        p = Person(c)
        assert p.consent(external_id="P-42", params={"STUDY": "s1", "SESS": "x.9"}).status_code == 200
        q = Person(c)
        assert q.consent(external_id="P-43", params={"SESS": "y"}).status_code == 200
        progress = c.get("/api/study/admin/progress", headers=ADMIN_H).json()["participants"]
        assert [(x["external_id"], x["params"], x["outcome"]) for x in progress] == [
            ("P-42", {"STUDY": "s1", "SESS": "x.9"}, None), ("P-43", {"SESS": "y"}, None)]
        people = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/participants.csv", headers=ADMIN_H).text)))
        assert [(x["external_id"], x["STUDY"], x["SESS"], x["outcome"]) for x in people] == [
            ("P-42", "s1", "x.9", ""), ("P-43", "", "y", "")]
        # kept across a restart of the flow (read back from the database)
        assert db_rows(db, "SELECT params FROM study_participants ORDER BY participant")[0] == (
            json.dumps({"STUDY": "s1", "SESS": "x.9"}),)


ATTENTION = """
[[questions.game]]
id = "check"
type = "attention"
text = "To show that you read this, choose Green."
options = ["Red", "Green", "Blue"]
answer = "Green"
on_fail = "{on_fail}"

[completion.screened_out]
code = "SCREENED"
redirect_url = "https://recruit.example/return?cc={{code}}"
"""


def test_a_failed_attention_check_screens_the_person_out_with_its_own_code(tmp_path):
    with study_client(tmp_path, extra=ATTENTION.format(on_fail="screen_out")) as c:
        db = c.flow.server.config.db
        page = [q for q in c.get("/api/study").json()["game_questions"] if q["id"] == "check"]
        assert page == [{"id": "check", "type": "choice", "text": "To show that you read this, choose Green.",
                         "options": ["Red", "Green", "Blue"], "required": True}]  # the right answer stays here
        ok, out = Person(c), Person(c)
        for q in (ok, out):
            _to_first_game(q)
            q.play("game")
            assert q.wait_moved()["kind"] == "game_questions"
        assert ok.answers(4, check="Green").status_code == 200 and ok.state["kind"] == "game"
        stage = out.state["stage"]
        r = out.answers(2, check="Red")
        assert r.status_code == 200, r.text
        assert out.state == {"stage": stage, "stages": len(c.study.plan(0)), "kind": "ended", "status": "dropped",
                             "outcome": "screened_out", "text": c.study.outcome("screened_out").text,
                             "questions": [], "game": None,
                             "completion": {"code": "SCREENED",
                                            "url": "https://recruit.example/return?cc=SCREENED"}}
        # the answers are kept; the study has ended for them: every request shows the outcome (410)
        assert db_rows(db, "SELECT value FROM study_answers WHERE question = 'check' ORDER BY participant") == [
            ('"Green"',), ('"Red"',)]
        r = c.get("/api/study/state", headers=out.auth)
        assert r.status_code == 410 and r.json()["state"]["outcome"] == "screened_out"
        assert out.post("game", stage=stage + 1).status_code == 410
        progress = c.get("/api/study/admin/progress", headers=ADMIN_H).json()
        assert [(x["status"], x["outcome"]) for x in progress["participants"]] == [("in_progress", None),
                                                                                  ("dropped", "screened_out")]
        assert sum(r_["in_progress"] for r_ in progress["rows"]) == 1  # their row is free again
        people = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/participants.csv", headers=ADMIN_H).text)))
        assert [(x["outcome"], x["attention_failed"]) for x in people] == [("", "0"), ("screened_out", "1")]


def test_a_failed_attention_check_with_on_fail_continue_is_counted_and_the_study_goes_on(tmp_path):
    with study_client(tmp_path, extra=ATTENTION.format(on_fail="continue")) as c:
        p = Person(c)
        _to_first_game(p)
        p.play("game")
        p.wait_moved()
        assert p.answers(3, check="Blue").status_code == 200 and p.state["kind"] == "game"
        assert p.answers(3, check="Blue").status_code == 409  # a replay of it changes nothing
        people = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/participants.csv", headers=ADMIN_H).text)))
        assert [(x["status"], x["attention_failed"]) for x in people] == [("in_progress", "1")]
        (row,) = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/games.csv", headers=ADMIN_H).text)))
        assert row["check"] == "Blue"


def test_nobody_in_the_lobby_in_time_ends_the_study_with_the_no_partner_outcome(tmp_path):
    extra = '[completion.no_partner]\ncode = "NOPARTNER"\n'
    with study_client(tmp_path, fourth="human", game_extra="lobby_timeout_seconds = 1.0", extra=extra) as c:
        p = Person(c)
        _to_first_game(p)
        while _agent_of(c, p) != "Noise":  # to the game with another person
            p.play("game")
            p.wait_moved()
            assert p.answers(3).status_code == 200
        t0 = time.time()
        msgs = p.play("game")  # connected, alone in the lobby: over when the timeout passes
        assert msgs[-1]["type"] == "over" and msgs[-1]["reason"] == "no partner came" and time.time() - t0 >= 1.0
        deadline = time.time() + 10
        while (r := c.get("/api/study/state", headers=p.auth)).status_code == 200 and time.time() < deadline:
            time.sleep(0.05)
        assert r.status_code == 410
        st = r.json()["state"]
        assert (st["kind"], st["outcome"], st["completion"]["code"]) == ("ended", "no_partner", "NOPARTNER")
        progress = c.get("/api/study/admin/progress", headers=ADMIN_H).json()["participants"]
        assert [(x["status"], x["outcome"]) for x in progress] == [("dropped", "no_partner")]
        db = c.flow.server.config.db
        assert db_rows(db, "SELECT g.status, g.end_reason, sg.status FROM games g JOIN study_games sg ON "
                           "sg.game = g.id WHERE sg.agent = 'Noise'") == [("aborted", "no partner came", "interrupted")]


def test_with_on_lobby_timeout_skip_the_person_goes_on_to_the_next_game(tmp_path):
    with study_client(tmp_path, fourth="human", game_extra='lobby_timeout_seconds = 1.0\non_lobby_timeout = "skip"'
                      ) as c:
        p = Person(c)
        _to_first_game(p)
        while _agent_of(c, p) != "Noise":
            p.play("game")
            p.wait_moved()
            assert p.answers(3).status_code == 200
        stage = p.state["stage"]
        p.play("game")
        st = p.wait_moved()
        assert st["stage"] == stage + 2 and st["kind"] in ("game", "final_questions")


def test_a_database_from_before_outcomes_gets_the_new_columns_and_keeps_its_people(tmp_path):
    """A study's database made before outcomes and recruiting parameters existed: opening it adds the columns
    (empty); its participants resume, a dropped one as timed out."""
    from jaxcook.web.storage import init_db

    db = tmp_path / "study.sqlite"
    init_db(db)
    con = sqlite3.connect(db)
    con.executescript("""
        CREATE TABLE study_participants (
            participant INTEGER PRIMARY KEY REFERENCES participants(id), study TEXT NOT NULL,
            token_sha256 TEXT NOT NULL UNIQUE, row INTEGER NOT NULL, stage INTEGER NOT NULL, status TEXT NOT NULL,
            practice_games INTEGER NOT NULL DEFAULT 0, external_id TEXT, created REAL NOT NULL, seen REAL NOT NULL,
            completed REAL);
        INSERT INTO participants (id, label, info, created) VALUES (1, 'test-study', '{}', 0),
            (2, 'test-study', '{}', 0);
        INSERT INTO study_participants VALUES (1, 'test-study', 'a', 0, 1, 'in_progress', 0, 'P1', 0, 0, NULL);
        INSERT INTO study_participants VALUES (2, 'test-study', 'b', 1, 1, 'dropped', 0, 'P2', 0, 0, NULL);
    """)
    con.commit()
    con.close()
    with study_client(tmp_path, db=db) as c:
        progress = c.get("/api/study/admin/progress", headers=ADMIN_H).json()["participants"]
        assert [(p["external_id"], p["status"], p["outcome"], p["params"]) for p in progress] == [
            ("P1", "in_progress", None, {}), ("P2", "dropped", "timed_out", {})]
        people = list(csv.DictReader(io.StringIO(c.get("/api/study/admin/participants.csv", headers=ADMIN_H).text)))
        assert [p["outcome"] for p in people] == ["", "timed_out"]
        assert Person(c).consent(params={"STUDY_ID": "s"}).status_code == 200  # the new columns are written
    assert db_rows(db, "SELECT params FROM study_participants WHERE participant = 3") == [('{"STUDY_ID": "s"}',)]
