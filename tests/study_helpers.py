"""Builders shared by the study tests: a small study file over the web tests' partners, a client, a participant
who plays and answers through the HTTP API and the websocket (as the page does)."""

from __future__ import annotations

import contextlib
import json
import secrets
import time
import warnings
from pathlib import Path

from test_web_helpers import BUCKETS, LAYOUT, live_app, partner_specs

from jaxcook.study.app import create_study_app
from jaxcook.study.config import load_study
from jaxcook.study.flow import study_partners
from jaxcook.web.partners import load_partner
from jaxcook.web.server import ServerConfig

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

ADMIN = "admin-token-for-tests-" + "x" * 8
_PARTNERS: dict = {}


def study_toml(steps: int = 12, tick_hz: float = 30.0, practice_max: int = 2, practice_min: int = 1,
               interrupted: str = "replay", max_attempts: int = 2, grace: float = 1.0, drop_minutes: float = 30.0,
               final: bool = True, fourth: str = "random", game_extra: str = "", extra: str = "") -> str:
    """A study file over the web tests' partners; ``game_extra``: more ``[game]`` keys; ``extra``: more TOML at
    the end (after ``[completion]``: ``[completion.<outcome>]``, ``[recruiting]``, more questions)."""
    s = partner_specs()
    final_q = """
[[questions.final]]
id = "experience"
type = "choice"
text = "How experienced are you with cooperative games?"
options = ["Beginner", "Intermediate", "Advanced"]

[[questions.final]]
id = "comments"
type = "text"
text = "Any comments?"
max_length = 200
""" if final else ""
    return f"""
[study]
name = "test-study"
title = "Cooking together"

[texts]
consent = "Please agree.\\n\\nIt is a test."
instructions = "Cook soups."
practice = "Practise."
debrief = "Thank you."

[game]
layout = "{LAYOUT}"
steps = {steps}
tick_hz = {tick_hz}
interrupted = "{interrupted}"
max_attempts = {max_attempts}
grace_seconds = {grace}
{game_extra}
[practice]
source = "random"
label = "Grey partner"
max_games = {practice_max}
min_games = {practice_min}
steps = 12

[[agents]]
name = "AA"
label = "Blue partner"
source = "{s['aa']}"

[[agents]]
name = "SelfPlay"
label = "Green partner"
source = "{s['ppo']}"

[[agents]]
name = "Cook"
label = "Orange partner"
source = "scripted"

[[agents]]
name = "Noise"
label = "Purple partner"
source = "{fourth}"

[order]
drop_after_minutes = {drop_minutes}

[[questions.game]]
id = "cooperative"
type = "likert"
text = "How cooperative did you feel your partner was?"
min = 1
max = 5
anchors = {{ 1 = "Not at all", 5 = "Very" }}

[[questions.game]]
id = "factors"
type = "text"
text = "What factors contributed?"
max_length = 500
{final_q}
[completion]
code = "DONE123"
{extra}
"""


def write_study(root: Path, **kw) -> Path:
    path = root / "study.toml"
    path.write_text(study_toml(**kw))
    return path


def study_config(db: Path, study) -> ServerConfig:
    """A server config for ``study`` (partners loaded once per process per spec)."""
    partners = study_partners(study, lambda spec, name: _partner(spec, name))
    return ServerConfig(db=db, admin_token=ADMIN, partners=partners, layouts=(study.game.layout,), open_play=False,
                        buckets=BUCKETS, warm_all=False)


def _partner(spec: str, name: str):
    if (spec, name) not in _PARTNERS:
        _PARTNERS[spec, name] = load_partner(spec, name=name)
    return _PARTNERS[spec, name]


def study_client(root: Path, db: Path | None = None, **kw) -> TestClient:
    study = load_study(write_study(root, **kw))
    app = create_study_app(study, study_config(db or root / "study.sqlite", study), countdown_s=0.0)
    c = TestClient(app)
    c.study, c.flow = study, app.state.flow
    return c


@contextlib.contextmanager
def live_study_server(root: Path, db: Path | None = None, **kw):
    """A real uvicorn server of a study in a thread of this process: yields (url, app)."""
    study = load_study(write_study(root, **kw))
    app = create_study_app(study, study_config(db or root / "study.sqlite", study), countdown_s=0.3)
    with live_app(app) as served:
        yield served


class Person:
    """A participant through the HTTP API: what the page sends, stage by stage."""

    def __init__(self, client: TestClient, token: str | None = None):
        self.c = client
        self.token = token
        self.state: dict | None = None

    @property
    def auth(self) -> dict:
        return {"authorization": f"Bearer {self.token}"} if self.token else {}

    def consent(self, **extra):
        r = self.c.post("/api/study/consent", json={"consent": True, **extra})
        if r.status_code == 200:
            self.token, self.state = r.json()["token"], r.json()["state"]
        return r

    def refresh(self) -> dict:
        r = self.c.get("/api/study/state", headers=self.auth)
        assert r.status_code == 200, r.text
        self.state = r.json()
        return self.state

    def post(self, action: str, stage: int | None = None, **body):
        r = self.c.post(f"/api/study/{action}", headers=self.auth,
                        json={"stage": self.state["stage"] if stage is None else stage, **body})
        if r.status_code == 200:
            self.state = r.json()
        return r

    def ok(self, action: str, **body) -> dict:
        r = self.post(action, **body)
        assert r.status_code == 200, r.text
        return self.state

    def play(self, action: str = "game", keys=None, until: str = "over", max_states: int = 10_000) -> list[dict]:
        """Start (or resume) the stage's game and play it: ``keys(step)`` -> an action or None; returns the
        messages. ``until="state"`` returns after the first state (the connection then closes)."""
        st = self.ok(action)
        assert st["game"] is not None, st
        msgs = []
        with self.c.websocket_connect("/ws") as ws:
            ws.send_text(json.dumps({"type": "hello", "token": st["game"]["token"]}))
            while len(msgs) < max_states:
                m = ws.receive_json()
                msgs.append(m)
                if m["type"] == "state":
                    a = keys(m["step"]) if keys else None
                    if a is not None:
                        ws.send_text(json.dumps({"type": "key", "action": a, "t": time.time() * 1000}))
                    if until == "state":
                        return msgs
                if m["type"] == "over":
                    break
        return msgs

    def wait_moved(self, timeout: float = 20.0) -> dict:
        """After a game's end the server moves the participant on (an end hook): wait for it."""
        before = (self.state["stage"], (self.state.get("practice") or {}).get("played"),
                  self.state.get("interrupted"))
        deadline = time.time() + timeout
        while time.time() < deadline:
            st = self.refresh()
            if (st["stage"], (st.get("practice") or {}).get("played"), st.get("interrupted")) != before:
                return st
            time.sleep(0.05)
        raise AssertionError(f"the participant never moved on from {before}")

    def answers(self, rating: int = 4, **extra):
        return self.post("answers", answers={"cooperative": rating, "factors": "it helped", **extra})

    def through(self, ratings=(4, 3, 5, 1), keys=None) -> None:
        """The whole study from consent on (the instructions, one practice game, every game and its
        questionnaire, the final questions); ``keys`` as :meth:`play`'s, in the study's games."""
        if self.token is None:
            assert self.consent().status_code == 200
        self.ok("next")  # instructions
        self.play("practice")
        self.wait_moved()
        self.ok("next")  # ready
        for rating in ratings:
            self.play("game", keys=keys)
            assert self.wait_moved()["kind"] == "game_questions"
            assert self.answers(rating).status_code == 200
        if self.state["kind"] == "final_questions":
            self.ok("answers", answers={"experience": "Beginner", "comments": ""})
        assert self.state["kind"] == "debrief", self.state


def fresh_token() -> str:
    return secrets.token_urlsafe(24)
