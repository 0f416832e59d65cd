"""A participant's way through a study, on the play server: consent, instructions, practice, the games in
their counterbalanced order, the questionnaires, the end.

:class:`StudyFlow` holds every participant's place (:meth:`Study.plan <jaxcook.study.config.Study.plan>` and
an index into it) and moves it only on a valid request for the stage it is at, or when the stage's game ends
(an end hook of :class:`~jaxcook.web.server.PlayServer`). Every move is committed (``jaxcook.study.store``)
before it is answered, so a reload, a lost connection or a restarted server resumes at the same stage.

Participants hold a study token (``Authorization: Bearer``; only its SHA-256 is stored); every request names the
stage the page shows, and a request for another stage (a replayed or stale request) changes nothing. Nothing is
stored before consent, and nothing for a person who declines (:meth:`StudyFlow.decline`). A game that ends
early is marked ``interrupted`` and, as the study file says, played again or skipped. A person not seen for
``[order] drop_after_minutes`` has dropped out: their order row is free again (completed rows stay balanced,
:mod:`jaxcook.study.assignment`) and their token ends.

Every participant leaves with an outcome (:data:`~jaxcook.study.config.OUTCOMES`), each with the study file's
code and redirect: ``completed`` (the debrief), ``screened_out`` (a failed attention check whose ``on_fail`` is
``"screen_out"``: the answers are kept, the study ends), ``timed_out`` (dropped for inactivity: told when they
come back), ``no_partner`` (nobody came to the lobby of the game with another person within
``game.lobby_timeout_seconds``, when ``on_lobby_timeout = "end"``) and ``declined``. A participant who left
before the end is ``dropped`` (their row is free again); their token then only shows their outcome (410).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import re
import secrets
import time
from typing import Any

from jaxcook.study.config import AnswerError, AttentionQuestion, Stage, Study, validate_answers
from jaxcook.study.store import COMPLETED, DROPPED, IN_PROGRESS, create_tables, outcome_of
from jaxcook.web import HUMAN, LIVE, Extension, Game, GameConfig, GameResult, Partner, PlayServer, Session, token_digest

#: the practice partner's name on the play server (agent names are the study file's)
PRACTICE = "__practice__"
_EXTERNAL_ID = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
#: the end reason of a lobby game nobody came to within ``game.lobby_timeout_seconds``
NO_PARTNER = "no partner came"


class StudyRequestError(ValueError):
    """A request the flow refuses; ``status`` is the HTTP code. Nothing was changed."""

    def __init__(self, message: str, status: int = 400, **extra):
        super().__init__(message)
        self.status = status
        self.extra = extra


@dataclasses.dataclass
class Participant:
    id: int
    token_sha256: str
    row: int
    stage: int
    status: str
    practice_games: int
    external_id: str | None
    seen: float
    plan: tuple[Stage, ...]
    outcome: str | None = None  # how they left (None: in progress); see the module docstring
    params: dict = dataclasses.field(default_factory=dict)  # the recruiting service's other URL parameters
    game: Game | None = None  # the live game of the current stage (or practice)
    session: Session | None = None
    attempts: dict = dataclasses.field(default_factory=dict)  # stage -> games started there
    interrupted: dict = dataclasses.field(default_factory=dict)  # stage -> interrupted games there
    lock: asyncio.Lock = dataclasses.field(default_factory=asyncio.Lock)

    @property
    def current(self) -> Stage:
        return self.plan[self.stage]


def study_partners(study: Study, load) -> tuple[Partner, ...]:
    """The play server's partners for ``study``: each agent under its own name, the practice partner under
    :data:`PRACTICE` (``load(spec, name)`` is ``jaxcook.web.load_partner``). Loaded once, at start."""
    out = [load(a.spec, a.name) for a in study.agents if a.kind != "human"]
    if study.practice.max_games > 0:
        out.append(load(study.practice.partner.spec, PRACTICE))
    return tuple(out)


class StudyFlow(Extension):
    """The study's live side, an :class:`~jaxcook.web.Extension` of the play server (its tables, its start,
    stop and game-end hooks; its routes are :mod:`jaxcook.study.app`'s, given at construction).
    ``countdown_s``: seconds between a game's page connecting and its first tick."""

    name = "study"

    def __init__(self, study: Study, server: PlayServer, countdown_s: float = 3.0, clock=time.time,
                 routes: tuple = ()):
        missing = [a.name for a in study.agents if a.kind != "human" and a.name not in server.partners]
        if study.practice.max_games > 0 and PRACTICE not in server.partners:
            missing.append(PRACTICE)
        if missing:
            raise ValueError(f"the play server has no partner(s) {missing}; build it with study_partners(study)")
        if study.game.layout not in server.layouts:
            raise ValueError(f"the play server does not serve {study.game.layout!r} (it has {list(server.layouts)})")
        self.study = study
        self.server = server
        self._routes = tuple(routes)
        self.countdown_s = countdown_s
        self.clock = clock
        self.design = study.design()
        self.participants: dict[int, Participant] = {}
        self.by_token: dict[str, int] = {}
        self.live: dict[int, list[tuple[int, int, bool]]] = {}  # game id -> [(participant, stage, practice)]
        self.lobby: dict[str, Game] = {}  # a human agent's name -> a game waiting for its second participant
        self.lobby_since: dict[int, float] = {}  # lobby game id -> when it opened (the event loop's clock)
        self._assign_lock = asyncio.Lock()
        self._watcher: asyncio.Task | None = None

    # ------------------------------------------------------------------------- the extension's hooks
    def routes(self) -> tuple:
        return self._routes

    def create_tables(self, con) -> None:
        create_tables(con)

    async def on_start(self) -> None:
        await self.start()

    async def on_stop(self) -> None:
        await self.stop()

    # ------------------------------------------------------------------------------- start, recovery
    async def start(self) -> None:
        """Load every participant of this study, settle the games a stopped server left (the tables exist:
        :meth:`create_tables` ran first)."""
        name = self.study.name

        def load(con):
            ps = con.execute("SELECT participant, token_sha256, row, stage, status, practice_games, external_id, "
                             "seen, outcome, params FROM study_participants WHERE study = ?", (name,)).fetchall()
            gs = con.execute("SELECT sg.game, sg.participant, sg.stage, sg.practice, sg.status, g.status FROM "
                             "study_games sg JOIN games g ON g.id = sg.game WHERE sg.study = ? ORDER BY sg.game",
                             (name,)).fetchall()
            return ps, gs

        ps, gs = await self.server.transaction(load)
        for pid, digest, row, stage, status, practice, ext, seen, outcome, params in ps:
            p = Participant(pid, digest, row, stage, status, practice, ext, seen, self.study.plan(row),
                            outcome_of(status, outcome), json.loads(params) if params else {})
            self.participants[pid] = p
            self.by_token[digest] = pid
        for gid, pid, stage, practice, status, game_status in gs:
            p = self.participants[pid]
            if not practice:
                p.attempts[stage] = p.attempts.get(stage, 0) + 1
                if status == "interrupted":
                    p.interrupted[stage] = p.interrupted.get(stage, 0) + 1
            if status == "live":  # the server stopped before the game's end reached the study
                await self._settle(p, gid, stage, bool(practice), "over" if game_status == "over" else "aborted")
        if any(a.kind == "human" for a in self.study.agents):
            self._watcher = asyncio.ensure_future(self._watch_lobby())

    async def stop(self) -> None:
        if self._watcher is not None:
            self._watcher.cancel()
            try:
                await self._watcher
            except (asyncio.CancelledError, Exception):
                pass

    async def _watch_lobby(self, every: float = 0.25) -> None:
        """End lobby games nobody joined within ``game.lobby_timeout_seconds`` (:data:`NO_PARTNER`)."""
        limit = self.study.game.lobby_timeout_s
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(every)
            now = loop.time()
            for g in list(self.lobby.values()):
                since = self.lobby_since.get(g.id)
                if since is not None and g.status == "waiting" and g.sessions[1] is None and now - since > limit:
                    self.lobby_since.pop(g.id, None)
                    g.loop.request_end(g, "aborted", NO_PARTNER)

    # ------------------------------------------------------------------------------------- requests
    def participant(self, token: str | None) -> Participant:
        if not token or not isinstance(token, str) or len(token) > 200:
            raise StudyRequestError("no study token: start from the study's first page", 401)
        pid = self.by_token.get(token_digest(token))
        if pid is None:
            raise StudyRequestError("unknown study token", 401)
        p = self.participants[pid]
        if p.status == DROPPED:
            raise self._gone(p)
        return p

    def _gone(self, p: Participant) -> StudyRequestError:
        """The answer to any request of a participant who left before the end: 410 and their outcome."""
        why = {"timed_out": "this session has expired (it was inactive for too long); thank you",
               "screened_out": "this study has ended for you; thank you",
               "no_partner": "this study has ended: nobody came for the game with another person; thank you"}
        return StudyRequestError(why.get(p.outcome, why["timed_out"]), 410, state=self.view(p))

    def _external(self, body: dict) -> tuple[str | None, dict]:
        """The recruiting service's id and the other kept URL parameters of a consent (or decline) body."""
        ext = body.get("external_id")
        if ext is not None and (not isinstance(ext, str) or not _EXTERNAL_ID.fullmatch(ext)):
            raise StudyRequestError("external_id: 1-64 letters, digits or _ . : -", 400)
        params = body.get("params", {})
        names = self.study.recruiting.params
        if not isinstance(params, dict):
            raise StudyRequestError(f"params: expected an object of URL parameters, got {type(params).__name__}")
        unknown = sorted(str(k)[:40] for k in params if k not in names)
        if unknown:
            raise StudyRequestError(f"params: unknown parameter(s) {unknown}; this study keeps {list(names)}")
        for k, v in params.items():
            if not isinstance(v, str) or not _EXTERNAL_ID.fullmatch(v):
                raise StudyRequestError(f"params.{k}: 1-64 letters, digits or _ . : -", 400)
        return ext, dict(params)

    async def decline(self, body: dict) -> dict:
        """Consent declined: the ``declined`` outcome's words, code and redirect. Nothing is stored (nor is
        the recruiting id, which only fills the redirect's ``{participant}``)."""
        _keys(body, set(), {"external_id", "params"})
        ext, _ = self._external(body)
        c = self.study.outcome("declined")
        return {"kind": "ended", "outcome": "declined", "text": c.text,
                "completion": {"code": c.code, "url": c.url(ext or "")}}

    async def consent(self, body: dict) -> dict:
        """Consent given: a participant, their order row and a token. Nothing is stored before this."""
        _keys(body, {"consent"}, {"external_id", "params"})
        if body["consent"] is not True:
            raise StudyRequestError("consent must be true to take part; nothing was stored", 400)
        ext, params = self._external(body)
        async with self._assign_lock:
            await self._expire()
            row = self.design.assign((p.row, p.status) for p in self.participants.values())
            if row is None:
                raise StudyRequestError("every order row has a participant in progress; please wait a moment "
                                        "and try again", 503, wait=True)
            token = secrets.token_urlsafe(24)
            now = self.clock()
            digest = token_digest(token)
            pid = await self.server.new_participant(self.study.name, {"study": self.study.name, "row": row})

            def insert(con):
                con.execute("INSERT INTO study_participants (participant, study, token_sha256, row, stage, status, "
                            "practice_games, external_id, created, seen, params) VALUES (?, ?, ?, ?, 1, ?, 0, ?, ?, "
                            "?, ?)", (pid, self.study.name, digest, row, IN_PROGRESS, ext, now, now,
                                      json.dumps(params) if params else None))

            await self.server.transaction(insert)
            p = Participant(pid, digest, row, 1, IN_PROGRESS, 0, ext, now, self.study.plan(row), params=params)
            self.participants[pid] = p
            self.by_token[digest] = pid
        return {"token": token, "state": self.view(p)}

    async def state(self, token: str | None) -> dict:
        p = self.participant(token)
        await self._touch(p)
        async with p.lock:  # a game's end being settled (its mark, then the move) is seen whole, never halfway
            return self.view(p)

    async def act(self, token: str | None, action: str, body: dict) -> dict:
        """``action`` ("next", "practice", "game", "answers") on the stage ``body["stage"]`` names."""
        p = self.participant(token)
        allowed = {"next": set(), "practice": set(), "game": set(), "answers": {"answers"}}
        if action not in allowed:
            raise StudyRequestError(f"unknown action {action!r}", 404)
        _keys(body, {"stage"} | allowed[action])
        stage = body["stage"]
        if isinstance(stage, bool) or not isinstance(stage, int):
            raise StudyRequestError(f"stage: expected an integer, got {type(stage).__name__}")
        async with p.lock:
            if p.status == DROPPED:
                raise self._gone(p)
            if stage != p.stage:
                raise StudyRequestError(f"stale request: it is for stage {stage}, this participant is at stage "
                                        f"{p.stage} ({p.current.kind}); nothing was changed", 409,
                                        state=self.view(p))
            kind = p.current.kind
            if action == "next":
                await self._next(p, kind)
            elif action == "practice":
                await self._start_practice(p, kind)
            elif action == "game":
                await self._start_game(p, kind)
            else:
                await self._answer(p, kind, body["answers"])
            await self._touch(p)
            return self.view(p)

    # ---------------------------------------------------------------------------------- the stages
    async def _next(self, p: Participant, kind: str) -> None:
        if kind == "instructions":
            await self._advance(p, p.stage + 1)
        elif kind == "practice":
            if p.game is not None:
                raise StudyRequestError("a practice game is still playing", 409)
            if p.practice_games < self.study.practice.min_games:
                raise StudyRequestError(f"play at least {self.study.practice.min_games} practice game(s) first "
                                        f"({p.practice_games} so far)", 409)
            await self._advance(p, p.stage + 1)
        else:
            raise StudyRequestError(f"'next' does not apply to the {kind} stage", 409)

    async def _start_practice(self, p: Participant, kind: str) -> None:
        if kind != "practice":
            raise StudyRequestError(f"no practice at the {kind} stage", 409)
        if p.game is not None and p.game.status in LIVE:
            return  # the page asked again (a reload): the same game
        if p.practice_games >= self.study.practice.max_games:
            raise StudyRequestError(f"all {self.study.practice.max_games} practice games are played", 409)
        pr = self.study.practice
        await self._new_game(p, PRACTICE, pr.partner.label, pr.steps, pr.record, practice=True)

    async def _start_game(self, p: Participant, kind: str) -> None:
        if kind != "game":
            raise StudyRequestError(f"no game at the {kind} stage", 409)
        if p.game is not None and p.game.status in LIVE:
            return  # a reload or a second click: the same game
        st = p.current
        if self.study.agent(st.agent).kind == "human":
            await self._pair(p, st)
            return
        await self._new_game(p, st.agent, st.label, self.study.game.steps, True, practice=False)

    async def _pair(self, p: Participant, st: Stage) -> None:
        """A game with another participant: join the one waiting at a game with this agent, or open one."""
        g = self.study.game
        waiting = self.lobby.get(st.agent)
        session = await self.server.new_session(p.id, may_replay=False)
        if waiting is not None and waiting.status == "waiting" and waiting.sessions[1] is None:
            del self.lobby[st.agent]
            self.server.seat(waiting, 1, session)
            await self.server.record_participants(waiting)
            game = waiting
        else:
            config = GameConfig(layout=g.layout, seats=(HUMAN, HUMAN), steps=g.steps, tick_hz=g.tick_hz,
                                rules=g.rules, on_disconnect="pause", grace_s=g.grace_s,
                                countdown_s=self.countdown_s, record=True, round_type="main")
            game = await self.server.create_game(config, [session, None])
            self.lobby[st.agent] = game
            self.lobby_since[game.id] = asyncio.get_running_loop().time()
        await self._register(p, game, session, st.agent, practice=False)

    async def _new_game(self, p: Participant, partner: str, label: str, steps: int, record: bool,
                        practice: bool) -> None:
        g = self.study.game
        seats = (HUMAN, partner) if g.human_seat == 0 else (partner, HUMAN)
        config = GameConfig(layout=g.layout, seats=seats, steps=steps, tick_hz=g.tick_hz, rules=g.rules,
                            on_disconnect="pause", grace_s=g.grace_s, countdown_s=self.countdown_s, record=record,
                            round_type="practice" if practice else "main", partner_label=label)
        session = await self.server.new_session(p.id, may_replay=False)
        game = await self.server.create_game(config, [session])
        await self._register(p, game, session, partner if not practice else PRACTICE, practice)

    async def _register(self, p: Participant, game: Game, session: Session, agent: str, practice: bool) -> None:
        p.game, p.session = game, session
        stage = p.stage
        self.live.setdefault(game.id, []).append((p.id, stage, practice))
        if not practice:
            p.attempts[stage] = p.attempts.get(stage, 0) + 1
        if game.config.record:
            st = p.current
            await self.server.transaction(lambda con: con.execute(
                "INSERT INTO study_games (game, participant, study, stage, position, agent, attempt, practice, "
                "status) VALUES (?, ?, ?, ?, ?, ?, ?, ?, 'live')",
                (game.id, p.id, self.study.name, stage, st.position, agent, p.attempts.get(stage, 0),
                 int(practice))))

    async def _answer(self, p: Participant, kind: str, answers: Any) -> None:
        if kind not in ("game_questions", "final_questions"):
            raise StudyRequestError(f"no questions at the {kind} stage", 409)
        st = p.current
        try:
            values = validate_answers(st.questions, answers)
        except AnswerError as e:
            raise StudyRequestError(str(e), 400) from None
        now, stage, name = self.clock(), p.stage, self.study.name
        nxt = stage + 1
        done = p.plan[nxt].kind == "debrief"
        screened = any(isinstance(q, AttentionQuestion) and q.on_fail == "screen_out" and not q.passed(values[q.id])
                       for q in st.questions)

        def write(con):
            con.executemany("INSERT INTO study_answers (participant, study, stage, position, agent, question, value, "
                            "time) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                            [(p.id, name, stage, st.position, st.agent, q, json.dumps(v), now)
                             for q, v in values.items()])
            if screened:  # the answers are kept; the study ends here for them (their row is free again)
                self._write_end(con, p, "screened_out", now)
            else:
                self._write_stage(con, p, nxt, done, now)

        await self.server.transaction(write)
        if screened:
            p.status, p.outcome = DROPPED, "screened_out"
        else:
            self._moved(p, nxt, done)

    # ------------------------------------------------------------------------------- moving on
    def _write_stage(self, con, p: Participant, stage: int, done: bool, now: float) -> None:
        con.execute("UPDATE study_participants SET stage = ?, status = ?, seen = ?, completed = ?, outcome = ? WHERE "
                    "participant = ? AND study = ?",
                    (stage, COMPLETED if done else p.status, now, now if done else None,
                     "completed" if done else None, p.id, self.study.name))

    def _write_end(self, con, p: Participant, outcome: str, now: float) -> None:
        con.execute("UPDATE study_participants SET status = ?, outcome = ?, seen = ? WHERE participant = ? AND "
                    "study = ?", (DROPPED, outcome, now, p.id, self.study.name))

    async def _end(self, p: Participant, outcome: str) -> None:
        """``p`` leaves before the end with ``outcome`` (dropped: their row is free again)."""
        await self.server.transaction(self._write_end, p, outcome, self.clock())
        p.status, p.outcome = DROPPED, outcome

    def _moved(self, p: Participant, stage: int, done: bool) -> None:
        p.stage = stage
        if done:
            p.status, p.outcome = COMPLETED, "completed"

    async def _advance(self, p: Participant, stage: int) -> None:
        stage = min(stage, len(p.plan) - 1)
        done = p.plan[stage].kind == "debrief"
        await self.server.transaction(self._write_stage, p, stage, done, self.clock())
        self._moved(p, stage, done)

    async def on_game_end(self, result: GameResult) -> None:
        """The play server's end hook: a study game ended (its last tick is committed)."""
        entries = self.live.pop(result.game, None)
        if entries is None:
            return
        for k, v in list(self.lobby.items()):
            if v.id == result.game:
                del self.lobby[k]
        self.lobby_since.pop(result.game, None)
        for pid, stage, practice in entries:
            p = self.participants[pid]
            async with p.lock:
                if p.game is not None and p.game.id == result.game:
                    p.game, p.session = None, None
                await self._settle(p, result.game, stage, practice, result.status, result.reason)

    async def _settle(self, p: Participant, gid: int, stage: int, practice: bool, status: str,
                      reason: str = "") -> None:
        """A game of ``p`` at ``stage`` ended with ``status`` ("over" or "aborted"): mark it, and move on."""
        outcome = "over" if status == "over" else "interrupted"
        if gid >= 0:  # recorded
            await self.server.transaction(lambda con: con.execute(
                "UPDATE study_games SET status = ? WHERE game = ? AND participant = ?", (outcome, gid, p.id)))
        if p.stage != stage or p.status != IN_PROGRESS:
            return
        if practice:
            if outcome == "over":
                p.practice_games += 1
                n = p.practice_games
                await self.server.transaction(lambda con: con.execute(
                    "UPDATE study_participants SET practice_games = ? WHERE participant = ? AND study = ?",
                    (n, p.id, self.study.name)))
            return
        if outcome == "over":
            await self._advance(p, stage + 1)
            return
        if reason == NO_PARTNER:  # nobody came to the lobby in time
            if self.study.game.on_lobby_timeout == "end":
                await self._end(p, "no_partner")
            else:
                await self._advance(p, stage + 2)  # past this game's questionnaire too
            return
        p.interrupted[stage] = p.interrupted.get(stage, 0) + 1
        g = self.study.game
        if g.interrupted == "skip" or p.attempts.get(stage, 0) >= g.max_attempts:
            await self._advance(p, stage + 2)  # past this game's questionnaire too

    async def _touch(self, p: Participant) -> None:
        now = self.clock()
        if now - p.seen > 5.0:  # at most one write per few seconds of polling
            p.seen = now
            await self.server.transaction(lambda con: con.execute(
                "UPDATE study_participants SET seen = ? WHERE participant = ? AND study = ?",
                (now, p.id, self.study.name)))

    async def _expire(self) -> None:
        """Participants in progress, without a live game, not seen for ``drop_after_s``: dropped."""
        now = self.clock()
        gone = [p for p in self.participants.values() if p.status == IN_PROGRESS and p.game is None
                and now - p.seen > self.study.order.drop_after_s]
        if not gone:
            return

        def write(con):
            con.executemany("UPDATE study_participants SET status = ?, outcome = ? WHERE participant = ? AND study = ?",
                            [(DROPPED, "timed_out", p.id, self.study.name) for p in gone])

        await self.server.transaction(write)
        for p in gone:
            p.status, p.outcome = DROPPED, "timed_out"

    # ----------------------------------------------------------------------------------------- views
    def view(self, p: Participant) -> dict:
        """What the page of participant ``p`` may know: their stage and what it needs; never agent names. One who
        left before the end sees ``kind = "ended"``: their outcome, its words, code and redirect."""
        if p.status == DROPPED:
            c = self.study.outcome(p.outcome or "timed_out")
            return {"stage": p.stage, "stages": len(p.plan), "kind": "ended", "status": p.status,
                    "outcome": p.outcome or "timed_out", "text": c.text, "questions": [], "game": None,
                    "completion": {"code": c.code, "url": c.url(p.external_id or str(p.id))}}
        st = p.current
        out = {"stage": p.stage, "stages": len(p.plan), "kind": st.kind, "status": p.status,
               "position": st.position, "games": len(self.study.agents), "label": st.label,
               "questions": [q.public() for q in st.questions], "game": None}
        if p.game is not None and p.game.status in LIVE and p.session is not None:
            out["game"] = {"token": p.session.token, "id": p.game.id}
        if st.kind == "practice":
            pr = self.study.practice
            out["practice"] = {"played": p.practice_games, "min": pr.min_games, "max": pr.max_games}
        if st.kind == "game":
            out["with_person"] = self.study.agent(st.agent).kind == "human"
            out["attempt"] = p.attempts.get(p.stage, 0)
            out["interrupted"] = p.interrupted.get(p.stage, 0)
        if st.kind == "debrief":
            c = self.study.completion
            out["completion"] = {"code": c.code, "url": c.url(p.external_id or str(p.id))}
        return out

    def progress(self) -> dict:
        """The admin's view: every participant's place, and completed / in progress per order row."""
        rows = [{"participant": p.id, "external_id": p.external_id, "params": p.params, "row": p.row,
                 "stage": p.stage, "kind": p.current.kind, "position": p.current.position, "status": p.status,
                 "outcome": p.outcome,
                 "practice_games": p.practice_games, "seen": p.seen,
                 "live_game": p.game.id if p.game is not None and p.game.status in LIVE else None}
                for p in sorted(self.participants.values(), key=lambda q: q.id)]
        done, busy = self.design.counts((p.row, p.status) for p in self.participants.values())
        return {"study": self.study.name, "participants": rows,
                "rows": [{"row": r, "order": list(self.design.order(r)), "completed": done[r], "in_progress": busy[r]}
                         for r in range(self.design.num_rows)]}


def _keys(body: Any, required: set[str], optional: set[str] = frozenset()) -> None:
    if not isinstance(body, dict):
        raise StudyRequestError(f"expected a JSON object, got {type(body).__name__}")
    missing = sorted(required - set(body))
    unknown = sorted(set(body) - required - set(optional))
    if missing:
        raise StudyRequestError(f"missing field(s) {missing}")
    if unknown:
        raise StudyRequestError(f"unknown field(s) {unknown}; expected {sorted(required | set(optional))}")
