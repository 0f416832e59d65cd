"""The study's own tables, beside the play server's (``jaxcook.web.storage``) in one SQLite database.

* ``study_participants(participant, study, token_sha256, row, stage, status, practice_games, external_id,
  created, seen, completed, outcome, params)``: one row per person who consented (nothing is stored before
  consent, nor for one who declines); ``stage`` indexes :meth:`Study.plan(row)
  <jaxcook.study.config.Study.plan>`, ``status`` is ``in_progress``, ``completed`` or ``dropped`` (left
  before the end: their order row is free again), ``outcome`` how they left (NULL while in progress; one of
  :data:`jaxcook.study.config.OUTCOMES`: ``completed``, ``screened_out``, ``timed_out``, ``no_partner``),
  ``external_id`` the recruiting service's id (``[recruiting] id_param``) and ``params`` the other URL
  parameters kept (JSON).
* ``study_games(game, participant, study, stage, position, agent, attempt, practice, status)``: every
  recorded game of the study, one row per participant in it (two for a game of two participants); ``status``
  ``live``, ``over`` or ``interrupted`` (ended early: the connection stayed lost, or the server stopped).
* ``study_answers(participant, study, stage, position, agent, question, value, time)``: every answer, as
  JSON, committed with the move to the next stage in one transaction.

The writes go through the play server's single writer (:meth:`Recorder.transaction`), so they are ordered
with the ticks; :func:`game_rows` and :func:`participant_table` read a database (live or copied) for the
exports and the analysis.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Sequence
from pathlib import Path

from jaxcook.study.config import Study
from jaxcook.web import open_readonly

SCHEMA = """
CREATE TABLE IF NOT EXISTS study_participants (
    participant INTEGER PRIMARY KEY REFERENCES participants(id), study TEXT NOT NULL,
    token_sha256 TEXT NOT NULL UNIQUE, row INTEGER NOT NULL, stage INTEGER NOT NULL, status TEXT NOT NULL,
    practice_games INTEGER NOT NULL DEFAULT 0, external_id TEXT, created REAL NOT NULL, seen REAL NOT NULL,
    completed REAL, outcome TEXT, params TEXT);
CREATE TABLE IF NOT EXISTS study_games (
    id INTEGER PRIMARY KEY, game INTEGER NOT NULL REFERENCES games(id),
    participant INTEGER NOT NULL REFERENCES participants(id), study TEXT NOT NULL, stage INTEGER NOT NULL,
    position INTEGER, agent TEXT NOT NULL, attempt INTEGER NOT NULL, practice INTEGER NOT NULL, status TEXT NOT NULL,
    UNIQUE (game, participant));
CREATE TABLE IF NOT EXISTS study_answers (
    id INTEGER PRIMARY KEY, participant INTEGER NOT NULL REFERENCES participants(id), study TEXT NOT NULL,
    stage INTEGER NOT NULL, position INTEGER, agent TEXT, question TEXT NOT NULL, value TEXT, time REAL NOT NULL,
    UNIQUE (participant, study, stage, question));
"""

IN_PROGRESS, COMPLETED, DROPPED = "in_progress", "completed", "dropped"
#: columns added since the first schema (a database made before gets them, empty, when a server opens it)
_ADDED = {"study_participants": (("outcome", "TEXT"), ("params", "TEXT"))}


class StudyStoreError(ValueError):
    """A database without this study's records."""


def create_tables(con: sqlite3.Connection) -> None:
    for stmt in SCHEMA.split(";"):
        if stmt.strip():
            con.execute(stmt)
    for table, columns in _ADDED.items():
        have = {r[1] for r in con.execute(f"PRAGMA table_info({table})")}
        for name, kind in columns:
            if name not in have:
                con.execute(f"ALTER TABLE {table} ADD COLUMN {name} {kind}")


def outcome_of(status: str, outcome: str | None) -> str | None:
    """How a participant left (None: still in progress); a dropped row of an older database timed out."""
    if outcome:
        return outcome
    return {COMPLETED: "completed", DROPPED: "timed_out"}.get(status)


def _columns(con: sqlite3.Connection) -> set[str]:
    return {r[1] for r in con.execute("PRAGMA table_info(study_participants)")}


def _connect(db: str | Path | sqlite3.Connection) -> tuple[sqlite3.Connection, bool]:
    if isinstance(db, sqlite3.Connection):
        return db, False
    return open_readonly(db), True


def _has_tables(con: sqlite3.Connection) -> bool:
    return con.execute("SELECT 1 FROM sqlite_master WHERE name = 'study_participants'").fetchone() is not None


def participant_table(db: str | Path | sqlite3.Connection, study: Study) -> list[dict]:
    """One row per participant of ``study``: id, the recruiting service's id and the other URL parameters
    kept (one column each), row, stage reached (its kind), status, outcome, games played, failed attention
    checks, the final questions' answers, times."""
    con, own = _connect(db)
    try:
        if not _has_tables(con):
            raise StudyStoreError(f"{db}: no study tables (not a study's database)")
        con.row_factory = sqlite3.Row
        cols = _columns(con)
        checks = [q for q in study.game_questions + study.final_questions if q.type == "attention"]
        out = []
        for p in con.execute("SELECT * FROM study_participants WHERE study = ? ORDER BY participant", (study.name,)):
            kept = json.loads(p["params"]) if "params" in cols and p["params"] else {}
            plan = study.plan(p["row"])
            stage = plan[min(p["stage"], len(plan) - 1)]
            games = con.execute("SELECT COUNT(*) FROM study_games WHERE participant = ? AND study = ? AND "
                                "practice = 0 AND status = 'over'", (p["participant"], study.name)).fetchone()[0]
            failed = 0
            for q in checks:
                for (v,) in con.execute("SELECT value FROM study_answers WHERE participant = ? AND study = ? AND "
                                        "question = ?", (p["participant"], study.name, q.id)):
                    failed += not q.passed(json.loads(v))
            row = {"participant": p["participant"], "external_id": p["external_id"] or "",
                   **{k: kept.get(k, "") for k in study.recruiting.params}, "row": p["row"],
                   "order": " ".join(study.design().order(p["row"])), "stage": p["stage"], "stage_kind": stage.kind,
                   "status": p["status"],
                   "outcome": outcome_of(p["status"], p["outcome"] if "outcome" in cols else None) or "",
                   "games": games, "practice_games": p["practice_games"], "attention_failed": failed,
                   "created": p["created"], "seen": p["seen"], "completed": p["completed"] or ""}
            for q in study.final_questions:
                a = con.execute("SELECT value FROM study_answers WHERE participant = ? AND study = ? AND "
                                "question = ? AND agent IS NULL", (p["participant"], study.name, q.id)).fetchone()
                row[q.id] = "" if a is None or json.loads(a[0]) is None else json.loads(a[0])
            out.append(row)
        return out
    finally:
        if own:
            con.close()


def game_rows(db: str | Path | sqlite3.Connection, study: Study, completed_only: bool = False) -> list[dict]:
    """The per-game table: one row per finished study game (not practice, not interrupted) with
    participant, agent (the researcher's name), label, position in the order, order row, score, steps,
    game id, the participant's status (``participant_status``: ``completed``, or ``in_progress`` / ``dropped``
    for one who has not finished, or left) and every per-game question's answer (``""`` if not answered).
    What ``eval/human_study.py`` analyses. ``completed_only``: only participants who finished the study."""
    con, own = _connect(db)
    try:
        if not _has_tables(con):
            raise StudyStoreError(f"{db}: no study tables (not a study's database)")
        con.row_factory = sqlite3.Row
        labels = study.labels
        sql = ("SELECT sg.game, sg.participant, sg.stage, sg.position, sg.agent, sp.row, sp.status AS pstatus, "
               "g.score, g.steps FROM study_games sg JOIN study_participants sp ON sp.participant = sg.participant "
               "JOIN games g ON g.id = sg.game WHERE sg.study = ? AND sg.practice = 0 AND sg.status = 'over' "
               "ORDER BY sg.participant, sg.position")
        out = []
        for r in con.execute(sql, (study.name,)):
            if completed_only and r["pstatus"] != COMPLETED:
                continue
            row = {"participant": r["participant"], "agent": r["agent"], "label": labels.get(r["agent"], ""),
                   "position": r["position"], "row": r["row"], "score": r["score"], "steps": r["steps"],
                   "game": r["game"], "participant_status": r["pstatus"]}
            answers = {a["question"]: json.loads(a["value"]) for a in con.execute(
                "SELECT question, value FROM study_answers WHERE participant = ? AND study = ? AND stage = ?",
                (r["participant"], study.name, r["stage"] + 1))}
            for q in study.game_questions:
                v = answers.get(q.id)
                row[q.id] = "" if v is None else v
            out.append(row)
        return out
    finally:
        if own:
            con.close()


def study_game_ids(db: str | Path, study: Study, practice: bool = False, completed_only: bool = False) -> list[int]:
    """The ids of the study's finished games (for the 2019 export), each once. ``completed_only``: only games
    whose every participant completed the study (one still in progress may yet withdraw)."""
    con, own = _connect(db)
    try:
        if not _has_tables(con):
            return []
        ids = [r[0] for r in con.execute("SELECT DISTINCT game FROM study_games WHERE study = ? AND "
                                         "status = 'over' AND practice <= ? ORDER BY game",
                                         (study.name, int(practice)))]
        if completed_only:
            status = game_participant_status(con, study, ids)
            ids = [g for g in ids if all(s == COMPLETED for s in status[g].values())]
        return ids
    finally:
        if own:
            con.close()


def game_participant_status(db: str | Path | sqlite3.Connection, study: Study,
                            games: Sequence[int]) -> dict[int, dict[int, str]]:
    """game id -> {participant id: their study status} for the participants in each of ``games``."""
    con, own = _connect(db)
    try:
        out: dict[int, dict[int, str]] = {g: {} for g in games}
        for g, pid, status in con.execute(
                "SELECT sg.game, sg.participant, sp.status FROM study_games sg JOIN study_participants sp ON "
                "sp.participant = sg.participant WHERE sg.study = ?", (study.name,)):
            if g in out:
                out[g][pid] = status
        return out
    finally:
        if own:
            con.close()


def counts(rows: Sequence[dict], study: Study) -> dict:
    """Games per agent and per (agent, position), from :func:`game_rows`'s rows (the admin view's table)."""
    per_agent = {a: 0 for a in study.agent_names}
    per_position = {a: [0] * len(study.agents) for a in study.agent_names}
    for r in rows:
        per_agent[r["agent"]] = per_agent.get(r["agent"], 0) + 1
        if r["agent"] in per_position and 1 <= r["position"] <= len(study.agents):
            per_position[r["agent"]][r["position"] - 1] += 1
    return {"per_agent": per_agent, "per_position": per_position}
