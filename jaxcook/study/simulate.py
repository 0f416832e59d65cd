"""Simulated participants: a program at the real study page, in a real browser, through the whole flow.

A :class:`SimulatedParticipant` opens ``/study`` in a Playwright browser page, ticks the consent box, reads the
instructions, plays its practice games and every study game with real key presses, answers every
questionnaire and reads the completion code: what a person does, so a study (its file, its server, its
database, its analysis) can be run end to end before anyone takes part. Its moves come from the scripted cook
(:func:`jaxcook.agents.scripted.greedy_action` on the state the page shows, a random move with probability
``epsilon``), or are random, or nothing (STAY). Its rating of a partner follows a stated rule,
:func:`rating_rule`: one point above the scale's bottom per soup the team served, capped at the top, so the
analysis has a known relation between score and rating to find. Other questions get fixed answers (the middle
of a scale, the first option, "simulated participant").

The browser is the caller's (Playwright's ``sync_api``; the tests launch Debian's chromium): this module
imports no browser library. ``eval/simulate_study.py`` runs a whole simulated study.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from jaxcook.agents.scripted import greedy_action
from jaxcook.env import EnvSpec
from jaxcook.env.interop import state_from_arrays
from jaxcook.env.layouts import build_layout, layout_spec
from jaxcook.env.types import Action
from jaxcook.web import decode_state

KEYS = {Action.NORTH: "ArrowUp", Action.SOUTH: "ArrowDown", Action.EAST: "ArrowRight", Action.WEST: "ArrowLeft",
        Action.INTERACT: "Space"}
MOVES = ("scripted", "random", "stay")
SOUP_POINTS = 20.0


class SimulationError(RuntimeError):
    """The page did not do what a participant needs (the message says what and at which stage)."""


def rating_rule(score: float, low: int, high: int) -> int:
    """The simulated rating: ``low`` plus one per soup served (``score / 20``), capped at ``high``."""
    return int(min(high, low + int(round(score / SOUP_POINTS))))


@dataclasses.dataclass
class SimulatedParticipant:
    moves: str = "scripted"
    epsilon: float = 0.1
    seed: int = 0
    practice_games: int = 1  # how many it plays before "I am ready" (at least the study's minimum)
    external_id: str | None = None
    timeout_s: float = 600.0  # for the whole study

    def __post_init__(self):
        if self.moves not in MOVES:
            raise ValueError(f"moves must be one of {MOVES}, got {self.moves!r}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {self.epsilon}")
        self.rng = np.random.default_rng(self.seed)
        self._greedy = jax.jit(greedy_action, static_argnums=1)
        self._layouts: dict = {}
        self.scores: list[float] = []
        self.ratings: list[int] = []
        self.stages: list[str] = []
        self._last_game = None

    # --------------------------------------------------------------------------------- the page
    def run(self, browser, url: str) -> dict:
        """Take part once, from a fresh browser context (its own storage); returns what it saw and did:
        ``{"code", "stages", "scores", "ratings", "seconds"}``."""
        t0 = time.time()
        context = browser.new_context(viewport={"width": 1000, "height": 800})
        page = context.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        query = f"?participant={self.external_id}" if self.external_id else ""
        try:
            page.goto(f"{url}/study{query}")
            self.page = page
            code = self._flow(t0)
        finally:
            context.close()
        if errors:
            raise SimulationError(f"the page raised: {errors[:3]}")
        return {"code": code, "stages": self.stages, "scores": self.scores, "ratings": self.ratings,
                "seconds": time.time() - t0}

    def study(self) -> dict:
        return self.page.evaluate("() => { const s = window.jaxcookStudy; return s ? {kind: s.kind, stage: s.stage, "
                                  "state: s.state, busy: s.busy, error: s.error} : null; }")

    def game(self) -> dict | None:
        return self.page.evaluate("() => { const j = window.jaxcook; return j ? {status: j.status, step: j.step, "
                                  "score: j.score, seat: j.seat, game: j.game, state: j.state, over: j.over, "
                                  "layout: j.welcome ? j.welcome.layout.name : null} : null; }")

    def _wait(self, predicate, what: str, timeout: float = 60.0, every: float = 0.02):
        deadline = time.time() + timeout
        while True:
            v = predicate()
            if v:
                return v
            if time.time() > deadline:
                s = self.study() or {}
                raise SimulationError(f"timed out after {timeout:g}s waiting for {what} (page at {s.get('kind')!r}, "
                                      f"stage {s.get('stage')}, error {s.get('error')!r})")
            time.sleep(every)

    def _flow(self, t0: float) -> str | None:
        self._wait(lambda: (s := self.study()) and s["kind"] not in ("loading",), "the page to load")
        last = None
        while time.time() - t0 < self.timeout_s:
            s = self._wait(lambda: (v := self.study()) and not v["busy"] and v, "the page to settle")
            key = (s["kind"], s["stage"], (s["state"] or {}).get("practice", {}).get("played"),
                   (s["state"] or {}).get("interrupted"))
            if key == last:
                time.sleep(0.05)
                continue
            last = key
            self.stages.append(s["kind"])
            done, code = self._stage(s)
            if done:
                return code
        raise SimulationError(f"not finished after {self.timeout_s:g}s")

    def _stage(self, s: dict) -> tuple[bool, str | None]:
        """Do what the stage ``s`` asks; (True, the completion code) at the end."""
        page = self.page
        kind = s["kind"]
        if kind == "consent":
            page.check("#agree")
            page.click("#consent-button")
            self._wait(lambda: self.study()["kind"] != "consent", "the consent to be taken")
        elif kind == "instructions":
            page.click("#instructions-next")
        elif kind == "practice":
            p = s["state"]["practice"]
            if p["played"] < max(self.practice_games, p["min"]) and p["played"] < p["max"]:
                page.click("#practice-play")
                self._play(s)
                played = p["played"]
                self._wait(lambda: (v := self.study())["kind"] != "practice"
                           or v["state"]["practice"]["played"] > played, "the practice game to count")
            else:
                page.click("#practice-ready")
        elif kind == "game":
            page.click("#game-start")
            score = self._play(s)
            stage, interrupted = s["stage"], s["state"].get("interrupted")
            v = self._wait(lambda: (v := self.study()) and (v["stage"] != stage or v["state"].get(
                "interrupted") != interrupted) and v, "the game to end")
            if v["kind"] == "game_questions":
                self.scores.append(score)
        elif kind in ("game_questions", "final_questions"):
            self._answer(s)
            stage = s["stage"]
            self._wait(lambda: self.study()["stage"] != stage, "the answers to be taken")
        elif kind == "debrief":
            return True, page.evaluate("() => document.getElementById('code').textContent") or None
        elif kind == "ended":  # left before the end (screened out, no partner, ...): that outcome's code
            return True, page.evaluate("() => document.getElementById('code').textContent") or None
        elif kind == "expired":
            raise SimulationError("the study said this session expired")
        return False, None

    # -------------------------------------------------------------------------------- a game
    def _play(self, s: dict) -> float:
        """Play the game the page just opened until it is over; returns its final score."""
        v = self._wait(lambda: (g := self.game()) and g["game"] is not None and g["game"] != self._last_game
                       and g["state"] is not None and g, "the game to start", timeout=120)
        self._last_game = v["game"]
        layout = v["layout"]
        if layout not in self._layouts:
            params = EnvSpec(layout, obs=None).params()
            terrain = np.asarray(build_layout(layout_spec(layout)).terrain)
            self._layouts[layout] = (params, terrain)
        params, terrain = self._layouts[layout]
        last, deadline = -1, time.time() + 3600
        while time.time() < deadline:
            v = self.game()
            if v["over"] is not None and v["over"].get("game") == v["game"]:
                return float(v["over"]["score"])
            if v["status"] != "playing" or v["step"] == last or v["state"] is None:
                time.sleep(0.005)
                continue
            last = v["step"]
            a = self._move(v, params, terrain)
            if a in KEYS:
                self.page.keyboard.press(KEYS[a])
        raise SimulationError("a game did not end within an hour")

    def _move(self, v: dict, params, terrain) -> int:
        if self.moves == "stay":
            return int(Action.STAY)
        if self.moves == "random" or self.rng.random() < self.epsilon:
            return int(self.rng.integers(0, 6))
        state = state_from_arrays(decode_state(v["state"], terrain))
        return int(self._greedy(state, int(v["seat"]), params))

    # ------------------------------------------------------------------------------ questions
    def _answer(self, s: dict) -> None:
        page = self.page
        questions = s["state"]["questions"]
        first_likert = next((q["id"] for q in questions if q["type"] == "likert"), None)
        for q in questions:
            if q["type"] == "likert":
                if q["id"] == first_likert and s["kind"] == "game_questions":
                    value = rating_rule(self.scores[-1] if self.scores else 0.0, q["min"], q["max"])
                    self.ratings.append(value)
                else:
                    value = (q["min"] + q["max"]) // 2
                page.check(f'input[name="{q["id"]}"][value="{value}"]')
            elif q["type"] == "choice":
                page.check(f'input[name="{q["id"]}"] >> nth=0')
            else:
                page.fill(f'textarea[name="{q["id"]}"]', "simulated participant")
        page.click("#questions-submit")
