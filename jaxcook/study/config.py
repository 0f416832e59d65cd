"""The study file: one TOML file that names everything a human study runs with, checked whole at start.

:func:`load_study` reads it (standard-library ``tomllib``) and returns a frozen :class:`Study`, or raises
:class:`StudyError` with the file and the dotted key of the first problem (``agents[2].label: ...``): a wrong
type or range, an unknown key, a duplicate or revealing label, a Likert scale without anchors at its ends, an
unknown layout, an agent source that is missing or not what it claims to be (the grammar of sources is
:mod:`jaxcook.sources`'s, the play server's). Nothing is loaded (no checkpoint, no jax array): the web layer
loads the agents' ``spec`` with ``jaxcook.web.load_partner`` at its start. :func:`validate_answer` checks one
questionnaire answer against its question (the web layer calls it on every answer it receives);
:func:`validate_answers` checks one page of them.

The keys, their types, defaults and ranges are documented in ``docs/human_study.md``; ``example.toml`` beside
this module (:func:`example_path`) is the AA study's file, complete.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar
from urllib.parse import quote, urlsplit

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser under its package name (tomli; python_version<'3.11')
    import tomli as tomllib

from jaxcook.env.layouts import LayoutError, canonical_name
from jaxcook.sources import SOURCE_KINDS, AgentSource
from jaxcook.study.assignment import Counterbalance

#: the play server's default tick rate (``jaxcook.web.DEFAULT_TICK_HZ``: the 2019 trials' ~6.7 steps/s)
DEFAULT_TICK_HZ = 6.67
#: the simulator's rule sets (``jaxcook.env.make_params``)
RULES = ("2019", "interact")
#: what an agent's ``source`` may turn out to be (its optional ``kind`` must match)
QUESTION_TYPES = ("likert", "text", "choice", "attention")
#: what a failed attention check leads to: the study ends for the person (the ``screened_out`` outcome), or
#: the answer is kept (and counted in the exports) and the study goes on
ATTENTION_ON_FAIL = ("screen_out", "continue")
#: the per-game table's own columns: no question may take their names
RESERVED_IDS = ("participant", "agent", "label", "position", "row", "score", "game", "steps", "practice",
                "participant_status")
#: how a participant leaves the study: each may have its own code and redirect (``[completion]`` is the first,
#: ``[completion.<outcome>]`` the others). ``completed``: the debrief; ``screened_out``: failed an attention
#: check whose ``on_fail`` is ``"screen_out"``; ``timed_out``: came back after ``order.drop_after_minutes`` of
#: inactivity (the service's "timed out" or "returned"); ``declined``: did not consent (nothing stored);
#: ``no_partner``: nobody came for the game with another person within ``game.lobby_timeout_seconds``
OUTCOMES = ("completed", "screened_out", "timed_out", "declined", "no_partner")
OUTCOME_TEXTS = {
    "screened_out": "Thank you for your time. This study ends here for you: an answer did not pass one of the "
                    "study's checks.",
    "timed_out": "This session has expired: it was inactive for too long. Thank you for your time.",
    "declined": "You chose not to take part. Nothing about you was stored. You may close this page.",
    "no_partner": "Nobody else arrived in time for the game with another person, so the study ends here. "
                  "Thank you for waiting.",
}
_PARAM = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,39}$")
#: words that give an agent away; a label may use none of them, nor any word of an agent's name
REVEALING = frozenset({"aa", "archetype", "archetypal", "archetypes", "random", "randomly", "scripted", "script",
                       "ppo", "bc", "selfplay", "sp", "fcp", "human", "humanaware", "trained", "cloned",
                       "cloning", "behaviour", "behavior", "self", "baseline", "coop", "ensemble"})
#: words an agent's name may share with labels (they name no agent)
GENERIC = frozenset({"agent", "agents", "partner", "partners", "ai", "model", "models", "bot", "player", "the",
                     "a", "an", "of", "with", "and"})
_ID = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_CODE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_PLACEHOLDER = re.compile(r"\{([^{}]*)\}")
_TEXT_KEYS = ("consent", "instructions", "practice", "debrief")
_MAX_TEXT = 100_000


class StudyError(ValueError):
    """A study file that cannot be run; the message names the file and the key."""


class AnswerError(ValueError):
    """An answer that does not fit its question; the message names the question."""


def example_path() -> Path:
    """The packaged example study file (the AA study's four agents)."""
    return Path(str(resources.files("jaxcook.study") / "example.toml"))


# ---------------------------------------------------------------------------------------------------------------
# the typed result


@dataclasses.dataclass(frozen=True)
class Texts:
    """What participants read (plain text; paragraphs split by blank lines; the page escapes it)."""

    consent: str
    instructions: str
    practice: str = ""
    debrief: str = "Thank you for taking part."


@dataclasses.dataclass(frozen=True)
class GameSettings:
    layout: str  # canonical name
    seconds: float
    tick_hz: float
    steps: int  # the game's length in ticks: round(seconds * tick_hz) (or as given)
    rules: str = "2019"
    human_seat: int = 0
    #: a game that ends early (the person's connection stayed lost past ``grace_s``, or the server restarted):
    #: "replay" starts that game again (up to ``max_attempts`` in all, then it is skipped), "skip" goes on to
    #: the next agent; either way the interrupted game stays in the database, marked
    interrupted: str = "replay"
    max_attempts: int = 2
    grace_s: float = 60.0  # how long a game waits, paused, for a lost connection to come back
    #: how long the first participant waits in the lobby of a game with another person before nobody came;
    #: then "end" (the ``no_partner`` outcome) or "skip" (on to the next game, its questionnaire too)
    lobby_timeout_s: float = 300.0
    on_lobby_timeout: str = "end"


@dataclasses.dataclass(frozen=True)
class Agent:
    """A partner: ``name`` for the researcher and the analysis, ``label`` for the participant (blinded);
    ``spec`` is what ``jaxcook.web.load_partner`` takes (builtins as written, paths made absolute)."""

    name: str
    label: str
    source: str  # as written in the file
    spec: str
    kind: str  # one of SOURCE_KINDS, as found on disk
    note: str = ""  # the researcher's own note (never shown to participants)


@dataclasses.dataclass(frozen=True)
class Practice:
    """Practice games (not part of the design; recorded with ``round_type="practice"`` or not at all)."""

    partner: Agent
    max_games: int  # 0: no practice
    min_games: int
    seconds: float
    steps: int
    record: bool = False


@dataclasses.dataclass(frozen=True)
class Order:
    design: str  # "williams"
    max_lead: int | None  # see jaxcook.study.assignment.next_row (0 in the file: None)
    #: a participant not seen for this long, and not finished, has dropped out: their row is free again and
    #: their token no longer continues the study (so completed rows stay balanced)
    drop_after_s: float = 1800.0


@dataclasses.dataclass(frozen=True)
class LikertQuestion:
    id: str
    text: str
    min: int
    max: int
    anchors: tuple[tuple[int, str], ...]  # (point, words), sorted; both ends always present
    required: bool = True
    type: ClassVar[str] = "likert"

    @property
    def points(self) -> tuple[int, ...]:
        return tuple(range(self.min, self.max + 1))

    def public(self) -> dict:
        return {"id": self.id, "type": self.type, "text": self.text, "min": self.min, "max": self.max,
                "anchors": {str(k): v for k, v in self.anchors}, "required": self.required}


@dataclasses.dataclass(frozen=True)
class TextQuestion:
    id: str
    text: str
    max_length: int = 1000
    required: bool = False
    type: ClassVar[str] = "text"

    def public(self) -> dict:
        return {"id": self.id, "type": self.type, "text": self.text, "max_length": self.max_length,
                "required": self.required}


@dataclasses.dataclass(frozen=True)
class ChoiceQuestion:
    id: str
    text: str
    options: tuple[str, ...]
    required: bool = True
    type: ClassVar[str] = "choice"

    def public(self) -> dict:
        return {"id": self.id, "type": self.type, "text": self.text, "options": list(self.options),
                "required": self.required}


@dataclasses.dataclass(frozen=True)
class AttentionQuestion:
    """An attention check: a single choice with one right ``answer``; a wrong one leads where ``on_fail`` says
    (:data:`ATTENTION_ON_FAIL`). The page sees a choice question (never the answer)."""

    id: str
    text: str
    options: tuple[str, ...]
    answer: str
    on_fail: str = "screen_out"
    required: bool = True
    type: ClassVar[str] = "attention"

    def passed(self, value) -> bool:
        return value == self.answer

    def public(self) -> dict:
        return {"id": self.id, "type": "choice", "text": self.text, "options": list(self.options),
                "required": self.required}


Question = LikertQuestion | TextQuestion | ChoiceQuestion | AttentionQuestion


@dataclasses.dataclass(frozen=True)
class Completion:
    """How a participant leaves (one of :data:`OUTCOMES`): a code to show and/or a URL to send them to
    (recruiting services), and for every outcome but ``completed`` (whose words are ``texts.debrief``) the
    words the page shows."""

    code: str | None = None
    redirect_url: str | None = None  # may hold {code} and {participant}
    text: str = ""

    def url(self, participant: str = "") -> str | None:
        if self.redirect_url is None:
            return None
        return self.redirect_url.replace("{code}", quote(self.code or "", safe="")).replace(
            "{participant}", quote(str(participant), safe=""))


@dataclasses.dataclass(frozen=True)
class Recruiting:
    """The URL parameters a recruiting service adds to the study link (Prolific's by default), kept per
    participant: ``id_param`` is their id on the service (the ``external_id``), ``params`` the others."""

    id_param: str = "PROLIFIC_PID"
    params: tuple[str, ...] = ("STUDY_ID", "SESSION_ID")


#: the kinds of :class:`Stage`, in the order a participant meets them
STAGE_KINDS = ("consent", "instructions", "practice", "game", "game_questions", "final_questions", "debrief")


@dataclasses.dataclass(frozen=True)
class Stage:
    """One step of a participant's way through the study (:meth:`Study.plan`); ``position`` (1-based),
    ``agent`` and ``label`` for a game and its questionnaire."""

    kind: str
    position: int | None = None
    agent: str | None = None
    label: str | None = None
    questions: tuple = ()


@dataclasses.dataclass(frozen=True)
class Study:
    name: str
    title: str
    path: Path  # the study file (absolute)
    root: Path  # what relative paths in it are relative to
    texts: Texts
    game: GameSettings
    practice: Practice
    agents: tuple[Agent, ...]
    order: Order
    game_questions: tuple[Question, ...]
    final_questions: tuple[Question, ...] = ()
    completion: Completion = Completion()
    #: the other outcomes' codes and redirects (:data:`OUTCOMES`); a missing one has no code, its default words
    outcomes: Mapping[str, Completion] = dataclasses.field(default_factory=dict)
    recruiting: Recruiting = Recruiting()

    def outcome(self, name: str) -> Completion:
        """The code, redirect and words of outcome ``name`` (one of :data:`OUTCOMES`)."""
        if name not in OUTCOMES:
            raise KeyError(f"no outcome {name!r}; outcomes: {list(OUTCOMES)}")
        if name == "completed":
            return self.completion
        return self.outcomes.get(name) or Completion(text=OUTCOME_TEXTS[name])

    @property
    def agent_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)

    @property
    def labels(self) -> dict[str, str]:
        """Agent name -> the label participants see."""
        return {a.name: a.label for a in self.agents}

    def agent(self, name: str) -> Agent:
        for a in self.agents:
            if a.name == name:
                return a
        raise KeyError(f"no agent {name!r} in {self.path.name}; agents: {list(self.agent_names)}")

    def question(self, qid: str) -> Question:
        for q in self.game_questions + self.final_questions:
            if q.id == qid:
                return q
        raise KeyError(f"no question {qid!r} in {self.path.name}")

    @property
    def rating_question(self) -> LikertQuestion | None:
        """The first per-game Likert question: the analysis's "rating"."""
        return next((q for q in self.game_questions if isinstance(q, LikertQuestion)), None)

    def design(self) -> Counterbalance:
        """The counterbalanced orders of :attr:`agents` (``order(row)`` gives names)."""
        return Counterbalance.williams(self.agent_names, self.order.max_lead)

    def plan(self, row: int) -> tuple[Stage, ...]:
        """The stages of a participant on row ``row`` of :meth:`design`: consent, instructions, practice (if
        ``max_games`` > 0), then per agent in the row's order its game and its questionnaire, the final
        questions (if any) and the debrief. The flow stores the index of the current stage to resume."""
        out = [Stage("consent"), Stage("instructions")]
        if self.practice.max_games > 0:
            out.append(Stage("practice", label=self.practice.partner.label))
        for pos, name in enumerate(self.design().order(row), start=1):
            label = self.labels[name]
            out += [Stage("game", pos, name, label), Stage("game_questions", pos, name, label, self.game_questions)]
        if self.final_questions:
            out.append(Stage("final_questions", questions=self.final_questions))
        out.append(Stage("debrief"))
        return tuple(out)

    def public(self) -> dict:
        """What the page may know: texts, lengths, labels and questions; never agent names, sources or the
        completion code (the flow reveals that at the end)."""
        return {"title": self.title, "texts": dataclasses.asdict(self.texts),
                "game": {"layout": self.game.layout, "seconds": self.game.seconds, "steps": self.game.steps,
                         "tick_hz": self.game.tick_hz},
                "practice": {"label": self.practice.partner.label, "max_games": self.practice.max_games,
                             "min_games": self.practice.min_games, "seconds": self.practice.seconds},
                "labels": [a.label for a in self.agents],
                "game_questions": [q.public() for q in self.game_questions],
                "final_questions": [q.public() for q in self.final_questions],
                "recruiting": {"id_param": self.recruiting.id_param, "params": list(self.recruiting.params)}}


# ---------------------------------------------------------------------------------------------------------------
# answers


def validate_answer(question: Question, value: Any) -> int | str | None:
    """``value`` checked against ``question`` and normalised: an int for a Likert question (an int, or a string
    of one, as a form sends it), the stripped text for a text question, the option for a choice; ``None`` for
    an unanswered optional question. Raises :class:`AnswerError` naming the question otherwise."""
    qid = getattr(question, "id", None)
    if not isinstance(question, (LikertQuestion, TextQuestion, ChoiceQuestion, AttentionQuestion)):
        raise AnswerError(f"not a question: {question!r}")
    if value is None or (isinstance(value, str) and not value.strip()):
        if question.required:
            raise AnswerError(f"{qid}: an answer is required")
        return None
    if isinstance(question, LikertQuestion):
        if isinstance(value, str) and re.fullmatch(r"\s*[+-]?\d{1,6}\s*", value):
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise AnswerError(f"{qid}: expected a whole number from {question.min} to {question.max}, got {value!r}")
        if not question.min <= value <= question.max:
            raise AnswerError(f"{qid}: {value} is outside the scale {question.min}..{question.max}")
        return value
    if not isinstance(value, str):
        raise AnswerError(f"{qid}: expected text, got {type(value).__name__}")
    text = value.replace("\r\n", "\n").strip()
    if "\x00" in text:
        raise AnswerError(f"{qid}: the answer contains a NUL character")
    if isinstance(question, TextQuestion):
        if len(text) > question.max_length:
            raise AnswerError(f"{qid}: {len(text)} characters; at most {question.max_length}")
        return text
    if text not in question.options:
        raise AnswerError(f"{qid}: {text!r} is not one of the options {list(question.options)}")
    return text


def validate_answers(questions: Sequence[Question], answers: Mapping[str, Any]) -> dict[str, int | str | None]:
    """One page of answers (question id -> value) checked: every question answered as required, no unknown
    id. Returns the normalised answers of every question (``None`` for an unanswered optional one)."""
    if not isinstance(answers, Mapping):
        raise AnswerError(f"answers must be a mapping of question id to value, got {type(answers).__name__}")
    known = {q.id for q in questions}
    unknown = sorted(str(k) for k in answers if k not in known)
    if unknown:
        raise AnswerError(f"unknown question id(s) {unknown}; this page asks {sorted(known)}")
    return {q.id: validate_answer(q, answers.get(q.id)) for q in questions}


# ---------------------------------------------------------------------------------------------------------------
# reading and checking the file

_MISSING = object()


class _Reader:
    """Typed access to one TOML table with its dotted path; :meth:`done` rejects the keys nobody read."""

    def __init__(self, data: Any, where: str, file: str):
        self.file, self.where = file, where
        if not isinstance(data, dict):
            self.fail(None, f"expected a table, got {_tname(data)}")
        self.data, self.used = data, set()

    def key(self, k: str | None) -> str:
        return self.where if k is None else (f"{self.where}.{k}" if self.where else k)

    def fail(self, k: str | None, msg: str):
        raise StudyError(f"{self.file}: {self.key(k)}: {msg}")

    def has(self, k: str) -> bool:
        return k in self.data

    def raw(self, k: str, default=_MISSING):
        self.used.add(k)
        if k not in self.data:
            if default is _MISSING:
                self.fail(k, "required key missing")
            return default
        return self.data[k]

    def str(self, k: str, default=_MISSING, max_len: int = 200, pattern: re.Pattern | None = None,
            hint: str = "") -> str:
        if k not in self.data and default is not _MISSING:
            return self.raw(k, default)
        v = self.raw(k)
        if not isinstance(v, str):
            self.fail(k, f"expected a string, got {_tname(v)}")
        if not v.strip():
            self.fail(k, "must not be empty")
        if len(v) > max_len:
            self.fail(k, f"at most {max_len} characters, got {len(v)}")
        if pattern is not None and not pattern.fullmatch(v):
            self.fail(k, f"{v!r} is not valid{hint}")
        return v

    def int(self, k: str, default=_MISSING, lo: int | None = None, hi: int | None = None) -> int:
        if k not in self.data and default is not _MISSING:
            return self.raw(k, default)
        v = self.raw(k)
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(k, f"expected an integer, got {_tname(v)}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            self.fail(k, f"must be in [{lo}, {hi}], got {v}")
        return v

    def float(self, k: str, default=_MISSING, lo: float = -math.inf, hi: float = math.inf,
              lo_open: bool = True) -> float:
        if k not in self.data and default is not _MISSING:
            return self.raw(k, default)
        v = self.raw(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(k, f"expected a number, got {_tname(v)}")
        if (v <= lo if lo_open else v < lo) or v > hi:
            self.fail(k, f"must be in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {v:g}")
        return float(v)

    def bool(self, k: str, default=_MISSING) -> bool:
        if k not in self.data and default is not _MISSING:
            return self.raw(k, default)
        v = self.raw(k)
        if not isinstance(v, bool):
            self.fail(k, f"expected true or false, got {_tname(v)}")
        return v

    def table(self, k: str, required: bool = True) -> _Reader:
        v = self.raw(k, _MISSING if required else {})
        return _Reader(v, self.key(k), self.file)

    def tables(self, k: str, required: bool = True) -> list[_Reader]:
        v = self.raw(k, _MISSING if required else [])
        if not isinstance(v, list):
            self.fail(k, f"expected an array of tables ([[{self.key(k)}]]), got {_tname(v)}")
        return [_Reader(item, f"{self.key(k)}[{i}]", self.file) for i, item in enumerate(v)]

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            known = sorted(self.used)
            self.fail(unknown[0], f"unknown key (known here: {', '.join(known) if known else 'none'})")


def _tname(v) -> str:
    if isinstance(v, bool):
        return f"a boolean ({str(v).lower()})"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    return f"{type(v).__name__} {v!r}"


def _text(r: _Reader, k: str, root: Path, default=_MISSING) -> str:
    """``k = "..."`` inline, or ``k_file = "path"`` (relative to the root), not both."""
    inline, file_key = r.has(k), f"{k}_file"
    if inline and r.has(file_key):
        r.fail(file_key, f"give {k} or {file_key}, not both")
    if r.has(file_key):
        rel = r.str(file_key, max_len=1000)
        path = (root / rel).resolve()
        if not path.is_file():
            r.fail(file_key, f"{rel}: no such file (relative to {root})")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            r.fail(file_key, f"{rel}: cannot be read as UTF-8 text ({e})")
        if not text.strip():
            r.fail(file_key, f"{rel} is empty")
        if len(text) > _MAX_TEXT:
            r.fail(file_key, f"{rel}: at most {_MAX_TEXT} characters")
        return text.strip()
    if not inline and default is not _MISSING:
        return default
    return r.str(k, max_len=_MAX_TEXT).strip()


def source_kind(source: str, root: Path) -> tuple[str, str]:
    """``(kind, spec)`` of an agent source, found on disk without loading it (:meth:`jaxcook.sources.AgentSource.parse`,
    the grammar ``jaxcook.web.load_partner`` reads): ``random``, ``human``, ``scripted[:EPS]``, ``zoo:KIND/LAYOUT``,
    a ``coop.json`` (or a directory holding one) of the AA agent, a BC model directory (``model.ckpt``), an FCP run
    (``stage2/population``), a training run (``population/``), or one checkpoint file. Relative paths are relative
    to ``root``; ``spec`` is absolute. Raises ``ValueError`` saying what is wrong."""
    src = AgentSource.parse(source, root)
    return src.kind, src.spec


def _words(s: str) -> set[str]:
    toks = re.findall(r"[a-z0-9]+", s.lower())
    return set(toks) | {a + b for a, b in zip(toks, toks[1:])}


def _agent(r: _Reader, root: Path, check_sources: bool, label_required: bool = True) -> Agent:
    name = r.str("name", max_len=40) if label_required else r.str("name", "practice", max_len=40)
    label = r.str("label", max_len=40) if label_required else r.str("label", "Practice partner", max_len=40)
    source = r.str("source", max_len=1000) if label_required else r.str("source", "random", max_len=1000)
    if "," in name or name != name.strip():
        r.fail("name", f"{name!r}: no commas and no surrounding spaces (names are listed comma-separated)")
    note = r.str("note", "", max_len=2000)
    kind_expected = r.str("kind", "", max_len=20)
    if kind_expected and kind_expected not in SOURCE_KINDS:
        r.fail("kind", f"{kind_expected!r} is not one of {list(SOURCE_KINDS)}")
    r.done()
    builtin = source in ("random", "human") or source.partition(":")[0] == "scripted"
    if check_sources or builtin:
        try:
            kind, spec = source_kind(source, root)
        except ValueError as e:
            r.fail("source", str(e))
    else:
        kind, spec = "unchecked", source
    if kind != "unchecked" and kind_expected and kind != kind_expected:
        r.fail("kind", f"{kind_expected!r} expected, but {source} is {kind!r} (see source_kind)")
    return Agent(name=name, label=label, source=source, spec=spec, kind=kind, note=note)


def _question(r: _Reader) -> Question:
    qid = r.str("id", max_len=40, pattern=_ID, hint=" (lowercase letters, digits and _, starting with a letter)")
    if qid in RESERVED_IDS:
        r.fail("id", f"{qid!r} is a column of the per-game table; reserved: {list(RESERVED_IDS)}")
    qtype = r.str("type", max_len=20)
    if qtype not in QUESTION_TYPES:
        r.fail("type", f"{qtype!r} is not one of {list(QUESTION_TYPES)}")
    text = r.str("text", max_len=2000)
    if qtype == "likert":
        lo, hi = r.int("min", 1, -100, 100), r.int("max", 5, -100, 100)
        if not 1 <= hi - lo <= 10:
            r.fail("max", f"a scale of 2 to 11 points, got min = {lo}, max = {hi}")
        a = r.table("anchors")
        anchors = {}
        for k in sorted(a.data):
            try:
                point = int(k)
            except ValueError:
                a.fail(k, "anchor keys are points of the scale (integers)")
            if not lo <= point <= hi:
                a.fail(k, f"{point} is outside the scale {lo}..{hi}")
            anchors[point] = a.str(k, max_len=200)
        for end in (lo, hi):
            if end not in anchors:
                a.fail(None, f"the scale's ends need anchors: missing {end} (have {sorted(anchors)})")
        q = LikertQuestion(qid, text, lo, hi, tuple(sorted(anchors.items())), r.bool("required", True))
    elif qtype == "text":
        q = TextQuestion(qid, text, r.int("max_length", 1000, 1, 10_000), r.bool("required", False))
    else:
        opts = r.raw("options")
        if not isinstance(opts, list) or not 2 <= len(opts) <= 20:
            r.fail("options", f"expected an array of 2 to 20 strings, got {_tname(opts)}")
        for i, o in enumerate(opts):
            if not isinstance(o, str) or not o.strip() or len(o) > 200 or o != o.strip():
                r.fail(f"options[{i}]", f"a non-empty string of at most 200 characters without surrounding "
                                        f"spaces, got {o!r}")
        if len(set(opts)) != len(opts):
            r.fail("options", f"options must be distinct, got {opts}")
        if qtype == "choice":
            q = ChoiceQuestion(qid, text, tuple(opts), r.bool("required", True))
        else:
            answer = r.str("answer", max_len=200)
            if answer not in opts:
                r.fail("answer", f"{answer!r} is not one of the options {opts}")
            on_fail = r.str("on_fail", "screen_out", max_len=20)
            if on_fail not in ATTENTION_ON_FAIL:
                r.fail("on_fail", f"{on_fail!r} is not one of {list(ATTENTION_ON_FAIL)}")
            if r.has("required") and r.raw("required") is not True:
                r.fail("required", "an attention check is always required")
            r.used.add("required")
            q = AttentionQuestion(qid, text, tuple(opts), answer, on_fail)
    r.done()
    return q


def parse_study(data: Mapping, path: str | Path, root: str | Path | None = None,
                check_sources: bool = True) -> Study:
    """A :class:`Study` from parsed TOML ``data`` (as :func:`load_study`, for a file already read).

    Long: it reads the study file's tables in the file's order with one reader, one short block each (study,
    texts, game, practice, agents, order, questions, recruiting, completion), so every error names its dotted key
    and the cross-checks (labels against names, the practice partner, the questions) see everything read before
    them; each entry's own reading is a helper (``_agent``, ``_question``, ``_completion``, ``_length``).
    """
    path = Path(path).resolve()
    root = path.parent if root is None else Path(root).resolve()
    top = _Reader(dict(data), "", path.name)

    s = top.table("study")
    name = s.str("name", max_len=64, pattern=_NAME, hint=" (letters, digits, '_', '.', '-')")
    title = s.str("title", max_len=200)
    s.done()

    t = top.table("texts")
    texts = Texts(consent=_text(t, "consent", root), instructions=_text(t, "instructions", root),
                  practice=_text(t, "practice", root, ""), debrief=_text(t, "debrief", root, Texts.debrief))
    t.used.update(_TEXT_KEYS + tuple(f"{k}_file" for k in _TEXT_KEYS))
    t.done()

    g = top.table("game")
    layout = g.str("layout", max_len=100)
    try:
        layout = canonical_name(layout)
    except LayoutError as e:
        g.fail("layout", str(e))
    tick_hz = g.float("tick_hz", DEFAULT_TICK_HZ, 0.0, 30.0)
    seconds, steps = _length(g, tick_hz)
    rules = g.str("rules", "2019", max_len=20)
    if rules not in RULES:
        g.fail("rules", f"{rules!r} is not one of {list(RULES)}")
    interrupted = g.str("interrupted", "replay", max_len=20)
    if interrupted not in ("replay", "skip"):
        g.fail("interrupted", f"{interrupted!r}: 'replay' (play that game again) or 'skip' (go on)")
    on_lobby = g.str("on_lobby_timeout", "end", max_len=20)
    if on_lobby not in ("end", "skip"):
        g.fail("on_lobby_timeout", f"{on_lobby!r}: 'end' (the no_partner outcome) or 'skip' (on to the next game)")
    game = GameSettings(layout, seconds, tick_hz, steps, rules, g.int("human_seat", 0, 0, 1), interrupted,
                        g.int("max_attempts", 2, 1, 10), g.float("grace_seconds", 60.0, 1.0, 3600.0, lo_open=False),
                        g.float("lobby_timeout_seconds", 300.0, 1.0, 3600.0, lo_open=False), on_lobby)
    g.done()

    p = top.table("practice", required=False)
    pr = _Reader({k: p.data[k] for k in ("name", "label", "source", "kind", "note") if k in p.data},
                 p.where or "practice", path.name)
    p.used.update(("name", "label", "source", "kind", "note"))
    partner = _agent(pr, root, check_sources, label_required=False)
    max_games = p.int("max_games", 5, 0, 100)
    min_games = p.int("min_games", min(1, max_games), 0, 100)
    if min_games > max_games:
        p.fail("min_games", f"at most max_games ({max_games}), got {min_games}")
    if p.has("seconds") or p.has("steps"):
        p_seconds, p_steps = _length(p, tick_hz)
    else:
        p_seconds, p_steps = seconds, steps
    practice = Practice(partner, max_games, min_games, p_seconds, p_steps, p.bool("record", False))
    p.done()

    agents = tuple(_agent(a, root, check_sources) for a in top.tables("agents"))
    where = top.key("agents")
    if len(agents) < 2:
        top.fail("agents", f"at least 2 agents ([[agents]] tables), got {len(agents)}")
    if len(agents) > 12:
        top.fail("agents", f"at most 12 agents, got {len(agents)}")
    seen_names, seen_labels = {}, {partner.label.strip().lower(): "practice.label"}
    revealing = set(REVEALING)
    for a in agents:
        revealing |= _words(a.name) - GENERIC
        whole = re.sub(r"[^a-z0-9]", "", a.name.lower())
        if whole and whole not in GENERIC:
            revealing.add(whole)
    for i, a in enumerate(agents):
        if a.name in seen_names:
            raise StudyError(f"{path.name}: {where}[{i}].name: {a.name!r} is also {seen_names[a.name]}")
        seen_names[a.name] = f"{where}[{i}].name"
        key = a.label.strip().lower()
        if key in seen_labels:
            raise StudyError(f"{path.name}: {where}[{i}].label: {a.label!r} is also {seen_labels[key]}; "
                             "participants must be able to tell the agents apart")
        seen_labels[key] = f"{where}[{i}].label"
        leak = sorted(_words(a.label) & revealing)
        if leak:
            raise StudyError(f"{path.name}: {where}[{i}].label: {a.label!r} gives an agent away ({', '.join(leak)}); "
                             "use a neutral label (a colour, a letter, an animal)")

    o = top.table("order", required=False)
    design = o.str("design", "williams", max_len=20)
    if design != "williams":
        o.fail("design", f"{design!r}: only 'williams' (a Williams Latin square) is implemented")
    lead = o.int("max_lead", 1, 0, 1000)
    drop = o.float("drop_after_minutes", 30.0, 1.0, 10080.0, lo_open=False)
    order = Order(design, None if lead == 0 else lead, 60.0 * drop)
    o.done()

    q = top.table("questions")
    game_q = tuple(_question(r) for r in q.tables("game"))
    final_q = tuple(_question(r) for r in q.tables("final", required=False))
    q.done()
    if not game_q:
        q.fail("game", "at least one per-game question ([[questions.game]])")
    ids = {}
    for group, qs in (("game", game_q), ("final", final_q)):
        for i, qq in enumerate(qs):
            if qq.id in ids:
                raise StudyError(f"{path.name}: questions.{group}[{i}].id: {qq.id!r} is also {ids[qq.id]}")
            ids[qq.id] = f"questions.{group}[{i}].id"

    c = top.table("completion", required=False)
    completion = _completion(c, with_text=False)
    outcomes = {}
    for outcome in OUTCOMES[1:]:
        if c.has(outcome):
            outcomes[outcome] = _completion(c.table(outcome), with_text=True, default_text=OUTCOME_TEXTS[outcome])
    c.done()

    rc = top.table("recruiting", required=False)
    id_param = rc.str("id_param", "PROLIFIC_PID", max_len=40, pattern=_PARAM,
                      hint=" (a URL parameter name: a letter, then letters, digits or _)")
    params = rc.raw("params", ["STUDY_ID", "SESSION_ID"])
    if not isinstance(params, list) or len(params) > 10:
        rc.fail("params", f"expected an array of at most 10 URL parameter names, got {_tname(params)}")
    for i, name_ in enumerate(params):
        if not isinstance(name_, str) or not _PARAM.fullmatch(name_):
            rc.fail(f"params[{i}]", f"{name_!r} is not a URL parameter name (a letter, then letters, digits or _)")
        if name_ == id_param:
            rc.fail(f"params[{i}]", f"{name_!r} is already recruiting.id_param")
    if len(set(params)) != len(params):
        rc.fail("params", f"names must be distinct, got {params}")
    recruiting = Recruiting(id_param, tuple(params))
    rc.done()
    top.done()
    return Study(name=name, title=title, path=path, root=root, texts=texts, game=game, practice=practice,
                 agents=agents, order=order, game_questions=game_q, final_questions=final_q, completion=completion,
                 outcomes=outcomes, recruiting=recruiting)


def _completion(c: _Reader, with_text: bool, default_text: str = "") -> Completion:
    """An outcome's ``code``, ``redirect_url`` (and ``text``) from its table."""
    code = c.str("code", None, max_len=64, pattern=_CODE, hint=" (letters, digits, '_' and '-')")
    url = c.str("redirect_url", None, max_len=2000)
    if url is not None:
        parts = urlsplit(url)
        if parts.scheme not in ("https", "http") or not parts.netloc:
            c.fail("redirect_url", f"an http(s) URL with a host, got {url!r}")
        bad = sorted(set(_PLACEHOLDER.findall(url)) - {"code", "participant"})
        if bad:
            c.fail("redirect_url", f"unknown placeholder(s) {bad}; use {{code}} and {{participant}}")
        if "{code}" in url and code is None:
            c.fail("redirect_url", f"uses {{code}}, but {c.key('code')} is not set")
    text = c.str("text", default_text, max_len=5000).strip() if with_text else ""
    if not with_text:
        return Completion(code, url)
    c.done()
    return Completion(code, url, text)


def _length(r: _Reader, tick_hz: float) -> tuple[float, int]:
    """(seconds, steps) from exactly one of ``seconds`` and ``steps``."""
    if r.has("seconds") and r.has("steps"):
        r.fail("steps", "give seconds or steps, not both")
    if r.has("steps"):
        steps = r.int("steps", lo=1, hi=6000)
        return steps / tick_hz, steps
    seconds = r.float("seconds", lo=0.0, hi=600.0)
    steps = int(round(seconds * tick_hz))
    if steps < 1:
        r.fail("seconds", f"{seconds:g} s at {tick_hz:g} ticks/s is no step")
    return seconds, steps


def load_study(path: str | Path, root: str | Path | None = None, check_sources: bool = True) -> Study:
    """Read and check a study file. ``root``: what its relative paths (agent sources, ``*_file`` texts) are
    relative to (default: the file's folder). ``check_sources=False`` skips the agents' files (e.g. to
    preview the questionnaire on a machine without the runs)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise StudyError(f"{path}: cannot read the study file ({e.strerror or e})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise StudyError(f"{path.name}: not UTF-8 text ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise StudyError(f"{path.name}: not valid TOML: {e}") from None
    return parse_study(data, path, root, check_sources)
