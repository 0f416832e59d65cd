"""The study page in a real browser (Debian's chromium via Playwright): simulated participants go through the
whole flow with real clicks and key presses, the analysis runs on what was recorded; a reload mid-game and
mid-questionnaire resumes where the person was; a server process killed mid-game and started again sends the
open page back to the game's stage by itself; the recruiting service's URL parameters are kept, and declining
consent stores nothing."""

from __future__ import annotations

import csv
import json
import signal
import sqlite3
import sys
from pathlib import Path

import pytest
from study_helpers import ADMIN, live_study_server, write_study
from test_study_process import _start
from test_web_helpers import free_port, self_signed_cert, wait_until

from jaxcook.study.config import load_study
from jaxcook.study.simulate import SimulatedParticipant, rating_rule
from jaxcook.study.store import game_rows, participant_table

CHROMIUM = Path("/usr/bin/chromium")
ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium "
                                 "(apt-get install chromium); Playwright drives it, no browser download"),
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]


@pytest.fixture(scope="module")
def browser():
    sync = pytest.importorskip("playwright.sync_api")
    with sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox", "--disable-gpu"])
        yield b
        b.close()



def _consent_to_practice(page, url: str) -> None:
    """Open the study at ``url``, agree, read the instructions and leave practice (min_games = 0)."""
    page.goto(url)
    wait_until(lambda: _study(page)["kind"] == "consent", what="the consent page")
    page.check("#agree")
    page.click("#consent-button")
    wait_until(lambda: _study(page)["kind"] == "instructions", what="the instructions")
    page.click("#instructions-next")
    wait_until(lambda: _study(page)["kind"] == "practice", what="practice")
    page.click("#practice-ready")

def test_two_simulated_participants_take_the_study_and_the_analysis_reads_the_database(browser, tmp_path):
    db = tmp_path / "study.sqlite"
    with live_study_server(tmp_path, db=db, steps=60, tick_hz=30.0) as (url, app):
        runs = [SimulatedParticipant(moves="scripted", epsilon=0.0, seed=i, external_id=f"sim{i}").run(browser, url)
                for i in range(2)]
    study = load_study(tmp_path / "study.toml")
    for r in runs:
        assert r["code"] == "DONE123"
        assert r["stages"][:3] == ["consent", "instructions", "practice"] and r["stages"][-1] == "debrief"
        assert len(r["scores"]) == 4 and r["ratings"] == [rating_rule(s, 1, 5) for s in r["scores"]]
    rows = game_rows(db, study, completed_only=True)
    assert len(rows) == 8 and {r["participant"] for r in rows} == {1, 2}
    # what the page showed as each game's score is what the database holds, and the rating beside it
    for pid, r in zip((1, 2), runs):
        mine = [x for x in rows if x["participant"] == pid]
        assert [x["score"] for x in mine] == r["scores"] and [x["cooperative"] for x in mine] == r["ratings"]
        assert len({x["agent"] for x in mine}) == 4
    assert max(s for r in runs for s in r["scores"]) >= 20  # the scripted cook served soups
    assert [p["external_id"] for p in participant_table(db, study)] == ["sim0", "sim1"]
    # the two participants had different orders (rows of the Williams square)
    orders = {tuple(x["agent"] for x in rows if x["participant"] == pid) for pid in (1, 2)}
    assert len(orders) == 2
    # the analysis on the database: the tables, the figures, per participant
    sys.path.insert(0, str(ROOT / "eval"))
    try:
        import human_study
    finally:
        sys.path.remove(str(ROOT / "eval"))
    out = tmp_path / "analysis"
    human_study.main(["--db", str(db), "--study", str(tmp_path / "study.toml"), "--out", str(out),
                      "--samples", "200", "--chains", "2", "--no-plot"])
    data = json.loads((out / "analysis.json").read_text())
    measures = {m["measure"]: m for m in data["measures"]}
    assert set(measures) == {"score", "cooperative"} and data["participants"] == 2
    desc = measures["score"]["descriptives"]
    assert desc["Cook"]["n"] == 2 and desc["Cook"]["mean"] == pytest.approx(
        sum(x["score"] for x in rows if x["agent"] == "Cook") / 2)
    # each participant's archetype weights from their recorded games (the study's AA agent's archetypes)
    with open(out / "profiles.csv") as f:
        profiles = list(csv.DictReader(f))
    assert [int(r["participant"]) for r in profiles] == [1, 2] and all(int(r["steps"]) == 240 for r in profiles)
    assert all(float(r["soups_delivered"]) >= 0 for r in profiles)
    assert sum(float(r["onions_boiled"]) for r in profiles) > 0  # the scripted cook potted onions
    link = data["archetypes"]
    assert link["agent"] == "AA" and link["n"] == 2
    for r, row in zip(profiles, link["rows"]):
        assert abs(float(r["w0"]) + float(r["w1"]) - 1.0) < 1e-5 and row["w0"] == pytest.approx(float(r["w0"]))
        assert row["score[AA]"] == next(x["score"] for x in rows if x["participant"] == int(r["participant"])
                                        and x["agent"] == "AA")


def _study(page) -> dict:
    return page.evaluate("() => { const s = window.jaxcookStudy; return {kind: s.kind, stage: s.stage, "
                         "state: s.state}; }")


def _game(page) -> dict:
    return page.evaluate("() => { const j = window.jaxcook; return {status: j.status, game: j.game, step: j.step, "
                         "over: j.over}; }")


def test_a_reload_mid_game_and_mid_questionnaire_resumes_where_the_person_was(browser, tmp_path):
    db = tmp_path / "study.sqlite"
    with live_study_server(tmp_path, db=db, steps=150, tick_hz=30.0, grace=20.0) as (url, app):
        context = browser.new_context()
        page = context.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        try:
            page.goto(f"{url}/study")
            wait_until(lambda: _study(page)["kind"] == "consent", what="the consent page")
            assert page.is_disabled("#consent-button")  # nothing goes without the box ticked
            page.check("#agree")
            page.click("#consent-button")
            wait_until(lambda: _study(page)["kind"] == "instructions", what="the instructions")
            page.click("#instructions-next")
            wait_until(lambda: _study(page)["kind"] == "practice", what="the practice stage")
            assert page.is_disabled("#practice-ready")  # min_games = 1
            page.click("#practice-play")
            wait_until(lambda: _study(page)["state"]["practice"]["played"] == 1, timeout=30, what="a practice game")
            page.click("#practice-ready")
            wait_until(lambda: _study(page)["kind"] == "game", what="the first game")
            heading = page.text_content("#game-heading")
            assert heading.startswith("Game 1 of 4: your partner is the ") and "partner" in heading
            page.click("#game-start")
            v = wait_until(lambda: (g := _game(page))["status"] == "playing" and g["step"] > 5 and g,
                           timeout=30, what="the game to play")
            gid = v["game"]
            partner = page.text_content("#partner-name")
            agents = load_study(tmp_path / "study.toml").agent_names
            assert partner.endswith("partner") and not any(a in partner for a in agents)  # blinded
            page.reload()  # mid-game: the page finds the same game again, which goes on to its end
            wait_until(lambda: _study(page)["kind"] in ("game", "game_questions"), what="the page after a reload")
            wait_until(lambda: _study(page)["kind"] == "game_questions", timeout=60, what="the game's end")
            con = sqlite3.connect(db)
            status, steps, reason = con.execute("SELECT status, steps, end_reason FROM games WHERE id = ?",
                                                (gid,)).fetchone()
            con.close()
            assert (status, steps) == ("over", 150), reason  # one game, played to its end across the reload
            page.check('input[name="cooperative"][value="2"]')
            page.fill('textarea[name="factors"]', "half written")
            stage = _study(page)["stage"]
            page.reload()  # mid-questionnaire: same stage, the draft kept
            wait_until(lambda: _study(page)["kind"] == "game_questions", what="the questionnaire after a reload")
            assert _study(page)["stage"] == stage
            assert page.is_checked('input[name="cooperative"][value="2"]')
            assert page.input_value('textarea[name="factors"]') == "half written"
            page.click("#questions-submit")
            wait_until(lambda: _study(page)["stage"] == stage + 1, what="the answers to be taken")
            assert _study(page)["kind"] == "game" and _study(page)["state"]["position"] == 2
            assert errors == []
        finally:
            context.close()
    study = load_study(tmp_path / "study.toml")
    (row,) = game_rows(db, study)
    assert row["game"] == gid and row["cooperative"] == 2 and row["factors"] == "half written"


def test_the_questionnaire_cannot_be_skipped_in_the_page(browser, tmp_path):
    write_study(tmp_path)
    with live_study_server(tmp_path, steps=12, tick_hz=30.0, practice_min=0) as (url, app):
        context = browser.new_context()
        page = context.new_page()
        try:
            _consent_to_practice(page, f"{url}/study")  # min_games = 0: straight on
            wait_until(lambda: _study(page)["kind"] == "game", what="the first game")
            page.click("#game-start")
            wait_until(lambda: _study(page)["kind"] == "game_questions", timeout=30, what="the questionnaire")
            stage = _study(page)["stage"]
            page.click("#questions-submit")  # nothing chosen
            assert "Please answer" in page.text_content("#questions-error")
            assert _study(page)["stage"] == stage
        finally:
            context.close()


def test_over_tls_at_its_public_name_the_page_keeps_the_recruiting_ids_and_recovers_from_a_kill(browser, tmp_path):
    """Deployed as docs/human_study.md says: uvicorn's TLS (a self-signed certificate made here) and the public
    origin the participants use (the browser resolves study.example.org to 127.0.0.1). That Host and Origin pass,
    others are refused (a foreign Host 400 with the security headers, a foreign Origin 403, also for wss); the
    page reaches the study at its public name over https and wss, with a recruiting service's URL parameters,
    which are kept. Then SIGKILL mid-game, a new server process on the same database: the page (never reloaded)
    learns that its game is gone, shows the game's stage again (interrupted) and the game starts again."""
    import ssl

    import httpx
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    pytest.importorskip("cryptography")
    cert, key = self_signed_cert(tmp_path, "study.example.org")
    tls = ssl.create_default_context(cafile=str(cert))
    study = write_study(tmp_path, steps=2000, tick_hz=30.0, practice_min=0)
    db, port = tmp_path / "study.sqlite", free_port()
    public = f"https://study.example.org:{port}"
    args = ("--ssl-certfile", str(cert), "--ssl-keyfile", str(key), "--public-origin", public)
    proc, url = _start(study, db, port, *args, tls=tls)
    other = browser.browser_type.launch(executable_path=str(CHROMIUM), args=[
        "--no-sandbox", "--disable-gpu", "--host-resolver-rules=MAP study.example.org 127.0.0.1"])
    try:
        with httpx.Client(verify=tls, base_url=url) as h:
            assert h.get("/api/study", headers={"host": f"study.example.org:{port}"}).status_code == 200
            r = h.get("/api/study", headers={"host": "evil.example"})
            assert r.status_code == 400 and "default-src 'self'" in r.headers["content-security-policy"]
            for headers, status in [({"origin": "https://evil.example"}, 403), ({"origin": f"http://study.example."
                                     f"org:{port}"}, 403), ({"origin": public, "content-type": "text/plain"}, 415)]:
                r = h.post("/api/study/consent", content=b'{"consent": true}',
                           headers={"content-type": "application/json", "host": f"study.example.org:{port}"} | headers)
                assert r.status_code == status, (headers, r.text)
        with pytest.raises(InvalidStatus) as refused:
            connect(f"wss://127.0.0.1:{port}/ws", ssl=tls, origin="https://evil.example")
        assert refused.value.response.status_code == 403
        context = other.new_context(ignore_https_errors=True)
        page = context.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        _consent_to_practice(page, f"{public}/study?PROLIFIC_PID=prolific-1&STUDY_ID=study9&SESSION_ID=sess3")
        wait_until(lambda: _study(page)["kind"] == "game", what="the first game")
        page.click("#game-start")
        first = wait_until(lambda: (g := _game(page))["status"] == "playing" and g["step"] > 5 and g,
                           timeout=30, what="the game to play over wss")["game"]
        stage = _study(page)["stage"]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        wait_until(lambda: _game(page)["status"] == "reconnecting", timeout=10, what="the page to notice")
        proc, _ = _start(study, db, port, *args, tls=tls)
        wait_until(lambda: (s := _study(page))["kind"] == "game" and s["state"]["interrupted"] == 1
                   and page.is_visible("#game-intro") and not page.is_visible("#game"), timeout=60,
                   what="the page to show the game's stage again")
        assert _study(page)["stage"] == stage and "interrupted" in page.text_content("#game-note")
        page.click("#game-start")
        wait_until(lambda: (g := _game(page))["status"] == "playing" and g["game"] != first and g,
                   timeout=30, what="the game to start again")
        assert errors == []
        context.close()
    finally:
        other.close()
        proc.kill()
        proc.wait()
    con = sqlite3.connect(db)
    rows = con.execute("SELECT external_id, params FROM study_participants").fetchall()
    con.close()
    assert [(e, json.loads(p)) for e, p in rows] == [("prolific-1", {"STUDY_ID": "study9", "SESSION_ID": "sess3"})]


def test_declining_in_the_page_stores_nothing_and_the_admin_page_shows_each_outcome(browser, tmp_path):
    extra = ('[completion.declined]\ncode = "NOCONSENT"\nredirect_url = "https://recruit.example/r?cc={code}&p='
             '{participant}"\n')
    db = tmp_path / "study.sqlite"
    with live_study_server(tmp_path, db=db, extra=extra) as (url, app):
        context = browser.new_context()
        page = context.new_page()
        try:
            page.goto(f"{url}/study?PROLIFIC_PID=p-7")
            wait_until(lambda: _study(page)["kind"] == "consent", what="the consent page")
            page.click("#decline-button")  # no box to tick: declining needs nothing
            wait_until(lambda: _study(page)["kind"] == "ended", what="the declined page")
            assert page.evaluate("() => window.jaxcookStudy.outcome") == "declined"
            assert page.text_content("#code") == "NOCONSENT" and page.is_visible("#completion-link")
            assert page.get_attribute("#completion-link", "href") == "https://recruit.example/r?cc=NOCONSENT&p=p-7"
            assert "Nothing about you was stored" in page.text_content("#debrief-text")
            con = sqlite3.connect(db)
            assert [con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in (
                "participants", "sessions", "events", "study_participants")] == [0, 0, 0, 0]
            con.close()
            # the admin page lists each participant's outcome: p-8 consents and goes away (timed out when p-10
            # arrives an hour later), p-9 and p-10 are in progress
            flow = app.state.flow
            for pid in ("p-8", "p-9", "p-10"):
                if pid == "p-10":
                    flow.participants[min(flow.participants)].seen -= 3600.0
                other = browser.new_context()
                q = other.new_page()
                q.goto(f"{url}/study?PROLIFIC_PID={pid}")
                wait_until(lambda q=q: _study(q)["kind"] == "consent", what="the consent page")
                q.check("#agree")
                q.click("#consent-button")
                wait_until(lambda q=q: _study(q)["kind"] == "instructions", what="the instructions")
                other.close()
            admin = page.context.new_page()
            admin.goto(f"{url}/admin?token={ADMIN}")
            admin.goto(f"{url}/study/admin")
            cells = wait_until(lambda: admin.eval_on_selector_all(
                "#participants tr", "rows => rows.map(r => [r.cells[1].textContent, r.cells[6].textContent])"),
                what="the admin's participants table")
            assert cells == [["p-8", "timed_out"], ["p-9", "(in progress)"], ["p-10", "(in progress)"]]
        finally:
            context.close()
