"""The study file: the packaged example loads whole; every kind of mistake fails at start with the file and the
dotted key; agent sources are found on disk by kind without loading them; answers are checked against their
questions."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import pytest

from jaxcook.study.config import (
    DEFAULT_TICK_HZ,
    OUTCOME_TEXTS,
    OUTCOMES,
    AnswerError,
    AttentionQuestion,
    ChoiceQuestion,
    Completion,
    LikertQuestion,
    Recruiting,
    StudyError,
    TextQuestion,
    example_path,
    load_study,
    parse_study,
    source_kind,
    tomllib,
    validate_answer,
    validate_answers,
)


def _ckpt(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"not loaded, only found")
    return path


@pytest.fixture
def project(tmp_path):
    """A project folder with the example study file and stand-ins for the runs it names."""
    models = [_ckpt(tmp_path / f"runs/coop_cramped_room/archetype{k}/population/seed0_ckpt3.ckpt") for k in range(3)]
    (tmp_path / "runs/coop_cramped_room/coop.json").write_text(json.dumps(
        {"archetypes": [[0.0] * 4] * 3, "models": [{"archetype": k, "model": str(m)} for k, m in enumerate(models)]}))
    _ckpt(tmp_path / "runs/fcp_cramped_room/stage1/population/seed0_ckpt4.ckpt")
    _ckpt(tmp_path / "runs/hp/cramped_room/ppo_bc_spmix/population/seed0_ckpt2.ckpt")
    shutil.copy(example_path(), tmp_path / "study.toml")
    return tmp_path


@pytest.fixture(scope="module")
def example_data():
    return tomllib.loads(example_path().read_text())


def test_the_example_study_loads_whole(project):
    s = load_study(project / "study.toml")
    assert (s.name, s.game.layout, s.game.seconds, s.game.tick_hz, s.game.steps) == (
        "aa-study", "cramped_room", 30.0, 6.67, 200)
    assert s.agent_names == ("AA", "SelfPlay", "HumanTrained", "Random")
    assert [a.kind for a in s.agents] == ["aa", "run", "run", "random"]
    assert s.agent("AA").spec == str(project / "runs/coop_cramped_room/coop.json")
    assert s.agent("Random").spec == "random"
    assert s.labels["AA"] == "Blue partner" and len(set(s.labels.values())) == 4
    assert (s.practice.partner.spec, s.practice.max_games, s.practice.min_games, s.practice.steps) == (
        "random", 10, 1, 200)
    assert s.rating_question.id == "cooperative" and s.rating_question.points == (1, 2, 3, 4, 5)
    assert s.rating_question.anchors[0] == (1, "Not at all cooperative")
    assert [q.type for q in s.game_questions] == ["likert", "text"]
    assert [q.id for q in s.final_questions] == ["experience", "human_vs_ai", "comments"]
    assert s.final_questions[0].options == ("Beginner", "Intermediate", "Advanced")
    assert "voluntary" in s.texts.consent and s.texts.instructions.startswith("You and your partner")
    assert s.completion.code == "COOK2024" and s.completion.url() is None
    design = s.design()
    assert design.num_rows == 4 and design.order(0) == ("AA", "SelfPlay", "Random", "HumanTrained")
    plan = s.plan(1)
    assert [st.kind for st in plan] == ["consent", "instructions", "practice"] + ["game", "game_questions"] * 4 + [
        "final_questions", "debrief"]
    games = [st for st in plan if st.kind == "game"]
    assert [st.agent for st in games] == list(design.order(1)) and [st.position for st in games] == [1, 2, 3, 4]
    assert games[0].label == s.labels[games[0].agent] and plan[4].questions == s.game_questions
    public = json.dumps(s.public())
    for secret in ("SelfPlay", "coop.json", "runs/", "COOK2024", "HumanTrained"):
        assert secret not in public
    assert "Blue partner" in public and "How cooperative" in public


def test_the_packaged_example_checks_without_its_runs():
    s = load_study(example_path(), check_sources=False)
    assert [a.kind for a in s.agents] == ["unchecked", "unchecked", "unchecked", "random"]
    with pytest.raises(StudyError, match=r"example.toml: agents\[0\].source: .*coop.json: no such file"):
        load_study(example_path())


def test_the_tick_rate_default_is_the_servers():
    pytest.importorskip("starlette")
    from jaxcook.web import DEFAULT_TICK_HZ as web_default

    assert DEFAULT_TICK_HZ == web_default


def _set(d: dict, dotted: str, value):
    """``d`` with the key at the dotted path (``agents.1.label``) set, or deleted when value is ``...``."""
    d = copy.deepcopy(d)
    *path, last = dotted.split(".")
    node = d
    for k in path:
        node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
    if isinstance(node, list):
        last = int(last)
    if value is ...:
        del node[last]
    else:
        node[last] = value
    return d


BAD = [
    # unknown keys, at every depth, by their dotted path
    ("extra", 1, "extra: unknown key"),
    ("game.lenght", 30, r"game.lenght: unknown key \(known here: .*layout.*seconds"),
    ("agents.0.lable", "x", r"agents\[0\].lable: unknown key"),
    ("questions.game.0.anchor", "x", r"questions.game\[0\].anchor: unknown key"),
    ("completion.url", "https://x.org", "completion.url: unknown key"),
    # missing keys
    ("texts.consent", ..., "texts.consent: required key missing"),
    ("study", ..., "study: required key missing"),
    ("game.seconds", ..., "game.seconds: required key missing"),
    ("agents.0.source", ..., r"agents\[0\].source: required key missing"),
    # types and ranges
    ("game.seconds", "30", "game.seconds: expected a number, got str '30'"),
    ("game.seconds", 0, r"game.seconds: must be in \(0, 600\], got 0"),
    ("game.tick_hz", 100, r"game.tick_hz: must be in \(0, 30\]"),
    ("game.steps", 200, "game.steps: give seconds or steps, not both"),
    ("game.human_seat", 2, r"game.human_seat: must be in \[0, 1\]"),
    ("game.rules", "2020", "game.rules: '2020' is not one of"),
    ("game.layout", "nowhere", "game.layout: unknown layout name 'nowhere'"),
    ("practice.max_games", True, "practice.max_games: expected an integer, got a boolean"),
    ("practice.min_games", 11, "practice.min_games: at most max_games"),
    ("practice.max_games", -1, r"practice.max_games: must be in \[0, 100\]"),
    ("study.name", "has space", "study.name: 'has space' is not valid"),
    ("texts.consent", "   ", "texts.consent: must not be empty"),
    ("agents", {"name": "x"}, "agents: expected an array of tables"),
    # agents: at least two, names and labels distinct, labels neutral, sources real
    ("agents", [{"name": "AA", "label": "Blue", "source": "random"}], "agents: at least 2 agents"),
    ("agents.1.name", "AA", r"agents\[1\].name: 'AA' is also agents\[0\].name"),
    ("agents.1.name", "A,B", r"agents\[1\].name: 'A,B': no commas"),
    ("practice.partner", "random", r"practice.partner: unknown key \(known here: .*source"),
    ("agents.1.label", "blue partner", r"agents\[1\].label: 'blue partner' is also agents\[0\].label"),
    ("agents.0.label", "Practice Partner", r"agents\[0\].label: .* is also practice.label"),
    ("agents.0.label", "Random partner", r"agents\[0\].label: 'Random partner' gives an agent away \(random\)"),
    ("agents.2.label", "The AA one", r"agents\[2\].label: .*gives an agent away \(aa\)"),
    ("agents.0.label", "Self-play", r"agents\[0\].label: .*gives an agent away \(self, selfplay\)"),
    ("agents.1.label", "Human trained", r"agents\[1\].label: .*away \(human, humantrained, trained\)"),
    ("agents.0.source", "runs/nope", r"agents\[0\].source: runs/nope: no such file or directory"),
    ("agents.3.source", "scripted:2", r"agents\[3\].source: scripted:EPSILON must be in \[0, 1\]"),
    ("agents.1.kind", "aa", r"agents\[1\].kind: 'aa' expected, but runs/fcp_cramped_room/stage1 is 'run'"),
    ("agents.1.kind", "ppo", r"agents\[1\].kind: 'ppo' is not one of"),
    ("agents.1.source", "runs", r"agents\[1\].source: .*a directory, but not a run"),
    # questions
    ("questions.game.0.anchors", {"1": "low"}, r"questions.game\[0\].anchors: the scale's ends need anchors: "
                                                r"missing 5"),
    ("questions.game.0.anchors.7", "high", r"questions.game\[0\].anchors.7: 7 is outside the scale 1..5"),
    ("questions.game.0.anchors.x", "high", r"questions.game\[0\].anchors.x: anchor keys are points"),
    ("questions.game.0.max", 1, r"questions.game\[0\].max: a scale of 2 to 11 points"),
    ("questions.game.0.max", 20, r"questions.game\[0\].max: a scale of 2 to 11 points"),
    ("questions.game.1.type", "slider", r"questions.game\[1\].type: 'slider' is not one of"),
    ("questions.game.1.id", "Factors", r"questions.game\[1\].id: 'Factors' is not valid"),
    ("questions.game.1.id", "score", r"questions.game\[1\].id: 'score' is a column of the per-game table"),
    ("questions.final.0.id", "factors", r"questions.final\[0\].id: 'factors' is also questions.game\[1\].id"),
    ("questions.final.0.options", ["Beginner"], r"questions.final\[0\].options: expected an array of 2 to 20"),
    ("questions.final.0.options", ["a", "a"], r"questions.final\[0\].options: options must be distinct"),
    ("questions.final.0.options", ["a", " b"], r"questions.final\[0\].options\[1\]: a non-empty string"),
    ("questions.game.1.max_length", 0, r"questions.game\[1\].max_length: must be in \[1, 10000\]"),
    ("questions.game", [], "questions.game: at least one per-game question"),
    # order and completion
    ("order.design", "random", "order.design: 'random': only 'williams'"),
    ("order.max_lead", -1, r"order.max_lead: must be in \[0, 1000\]"),
    ("completion.code", "a b", "completion.code: 'a b' is not valid"),
    ("completion.redirect_url", "ftp://x.org/done", "completion.redirect_url: an http\\(s\\) URL"),
    ("completion.redirect_url", "https://x.org/?pid={pid}", r"completion.redirect_url: unknown placeholder\(s\) "
                                                           r"\['pid'\]"),
    # the other outcomes, recruiting, the lobby
    ("completion.finished", {"code": "X"}, "completion.finished: unknown key"),
    ("completion.screened_out.code", "a b", "completion.screened_out.code: 'a b' is not valid"),
    ("completion.screened_out.url", "x", r"completion.screened_out.url: unknown key \(known here: code, "),
    ("completion.timed_out", {"redirect_url": "https://x.org/?cc={code}"}, r"completion.timed_out.redirect_url: uses "
                                                                           r"\{code\}, but completion.timed_out.code"),
    ("completion.declined.text", "", "completion.declined.text: must not be empty"),
    ("completion.no_partner", "NOPARTNER", "completion.no_partner: expected a table"),
    ("recruiting.id_param", "1pid", r"recruiting.id_param: '1pid' is not valid \(a URL parameter name"),
    ("recruiting.params", "STUDY_ID", "recruiting.params: expected an array of at most 10"),
    ("recruiting.params", ["STUDY_ID", "STUDY_ID"], "recruiting.params: names must be distinct"),
    ("recruiting.params", ["PROLIFIC_PID"], r"recruiting.params\[0\]: 'PROLIFIC_PID' is already recruiting.id_param"),
    ("recruiting.params", ["a-b"], r"recruiting.params\[0\]: 'a-b' is not a URL parameter name"),
    ("recruiting.param", ["X"], "recruiting.param: unknown key"),
    ("game.lobby_timeout_seconds", 0, r"game.lobby_timeout_seconds: must be in \[1, 3600\]"),
    ("game.on_lobby_timeout", "wait", "game.on_lobby_timeout: 'wait': 'end'"),
    # an attention check
    ("questions.final.0.type", "attention", r"questions.final\[0\].answer: required key missing"),
]
ATTENTION = {"id": "check", "type": "attention", "text": "Choose B.", "options": ["A", "B"], "answer": "B"}
BAD += [
    ("questions.final.0", ATTENTION | {"answer": "C"}, r"questions.final\[0\].answer: 'C' is not one of the options"),
    ("questions.final.0", ATTENTION | {"on_fail": "ignore"}, r"questions.final\[0\].on_fail: 'ignore' is not one of "
                                                             r"\['screen_out', 'continue'\]"),
    ("questions.final.0", ATTENTION | {"required": False}, r"questions.final\[0\].required: an attention check is "
                                                           "always required"),
    ("questions.final.0", ATTENTION | {"options": ["B"]}, r"questions.final\[0\].options: expected an array of 2"),
    ("questions.final.0", ATTENTION | {"id": "participant_status"}, r"questions.final\[0\].id: 'participant_status' "
                                                                   "is a column"),
]


@pytest.mark.parametrize("key, value, message", BAD, ids=[f"{k}={v!r}"[:60] for k, v, _ in BAD])
def test_a_bad_study_file_names_the_key(project, example_data, key, value, message):
    with pytest.raises(StudyError, match=r"^study.toml: " + message):
        parse_study(_set(example_data, key, value), project / "study.toml")


def test_more_bad_sources_and_completion(project, example_data):
    empty = project / "runs/empty_run/population"
    empty.mkdir(parents=True)
    with pytest.raises(StudyError, match=r"agents\[1\].source: .*a run with no checkpoints"):
        parse_study(_set(example_data, "agents.1.source", "runs/empty_run"), project / "study.toml")
    (project / "bad.json").write_text(json.dumps({"archetypes": []}))
    with pytest.raises(StudyError, match=r"agents\[0\].source: .*bad.json is not a coop.json"):
        parse_study(_set(example_data, "agents.0.source", "bad.json"), project / "study.toml")
    coop = project / "runs/coop_cramped_room/coop.json"
    d = json.loads(coop.read_text())
    d["models"][1]["model"] = str(project / "gone.ckpt")
    coop.write_text(json.dumps(d))
    with pytest.raises(StudyError, match=r"agents\[0\].source: .*models\[1\].model '.*gone.ckpt' is not a file"):
        parse_study(example_data, project / "study.toml")
    no_code = _set(_set(example_data, "completion.code", ...), "completion.redirect_url", "https://x.org/?cc={code}")
    with pytest.raises(StudyError, match=r"completion.redirect_url: uses \{code\}, but completion.code is not set"):
        parse_study(no_code, project / "study.toml", check_sources=False)


def test_file_errors_name_the_file_and_line(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text('[study]\nname = "x"\ntitle = \n')
    with pytest.raises(StudyError, match=r"broken.toml: not valid TOML: .*line 3"):
        load_study(bad)
    with pytest.raises(StudyError, match="nowhere.toml: cannot read the study file"):
        load_study(tmp_path / "nowhere.toml")
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(StudyError, match="broken.toml: not UTF-8"):
        load_study(bad)


def test_texts_may_come_from_files_relative_to_the_study(project, example_data):
    (project / "texts").mkdir()
    (project / "texts/consent.txt").write_text("\nI agree to the terms.\n")
    d = _set(_set(example_data, "texts.consent", ...), "texts.consent_file", "texts/consent.txt")
    assert parse_study(d, project / "study.toml").texts.consent == "I agree to the terms."
    with pytest.raises(StudyError, match="texts.consent_file: give consent or consent_file, not both"):
        parse_study(_set(example_data, "texts.consent_file", "texts/consent.txt"), project / "study.toml")
    with pytest.raises(StudyError, match=r"texts.consent_file: texts/none.txt: no such file"):
        parse_study(_set(d, "texts.consent_file", "texts/none.txt"), project / "study.toml")
    # a root other than the file's folder
    elsewhere = project / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(project / "study.toml", elsewhere / "study.toml")
    assert load_study(elsewhere / "study.toml", root=project).root == project
    with pytest.raises(StudyError, match=r"agents\[0\].source"):
        load_study(elsewhere / "study.toml")


def test_steps_game_length_and_practice_length(project, example_data):
    d = _set(_set(example_data, "game.seconds", ...), "game.steps", 150)
    d = _set(d, "practice.seconds", 10)
    s = parse_study(d, project / "study.toml")
    assert s.game.steps == 150 and s.game.seconds == pytest.approx(150 / 6.67)
    assert (s.practice.seconds, s.practice.steps) == (10.0, 67)
    s = parse_study(_set(example_data, "order.max_lead", 0), project / "study.toml")
    assert s.order.max_lead is None and s.design().max_lead is None


def test_every_kind_of_source_is_found_without_loading(project):
    root = project
    assert source_kind("random", root) == ("random", "random")
    assert source_kind("scripted:0.05", root) == ("scripted", "scripted:0.05")
    assert source_kind("runs/coop_cramped_room/coop.json", root)[0] == "aa"
    assert source_kind("runs/coop_cramped_room", root)[0] == "aa"
    assert source_kind("runs/fcp_cramped_room/stage1", root)[0] == "run"
    ck = "runs/fcp_cramped_room/stage1/population/seed0_ckpt4.ckpt"
    assert source_kind(ck, root) == ("checkpoint", str(root / ck))
    _ckpt(root / "runs/bc/cramped_room/train/model.ckpt")
    assert source_kind("runs/bc/cramped_room/train", root)[0] == "bc"
    _ckpt(root / "runs/fcp2/stage2/population/seed0_ckpt9.ckpt")
    assert source_kind(str(root / "runs/fcp2"), Path("/")) == ("fcp", str(root / "runs/fcp2"))
    for bad, msg in (("scripted:x", "needs a number"), ("runs/none", "no such file"), ("runs", "not a run")):
        with pytest.raises(ValueError, match=msg):
            source_kind(bad, root)


LIKERT = LikertQuestion("cooperative", "How cooperative?", 1, 5, ((1, "no"), (5, "very")))
TEXT = TextQuestion("factors", "Why?", max_length=10)
CHOICE = ChoiceQuestion("experience", "How much?", ("Beginner", "Advanced"))


@pytest.mark.parametrize("question, value, expect", [
    (LIKERT, 3, 3), (LIKERT, "5", 5), (LIKERT, " 1 ", 1), (TEXT, "  fine \r\n", "fine"), (TEXT, "", None),
    (TEXT, None, None), (CHOICE, "Advanced", "Advanced"),
])
def test_answers_are_normalised(question, value, expect):
    assert validate_answer(question, value) == expect


@pytest.mark.parametrize("question, value, message", [
    (LIKERT, 6, "cooperative: 6 is outside the scale 1..5"),
    (LIKERT, 0, "cooperative: 0 is outside the scale 1..5"),
    (LIKERT, "7", "cooperative: 7 is outside the scale 1..5"),
    (LIKERT, 3.5, "cooperative: expected a whole number from 1 to 5, got 3.5"),
    (LIKERT, True, "cooperative: expected a whole number from 1 to 5, got True"),
    (LIKERT, "three", "cooperative: expected a whole number"),
    (LIKERT, None, "cooperative: an answer is required"),
    (LIKERT, " ", "cooperative: an answer is required"),
    (TEXT, "x" * 11, "factors: 11 characters; at most 10"),
    (TEXT, 5, "factors: expected text, got int"),
    (TEXT, "a\x00b", "factors: the answer contains a NUL"),
    (CHOICE, "Expert", r"experience: 'Expert' is not one of the options \['Beginner', 'Advanced'\]"),
    (CHOICE, ["Beginner"], "experience: expected text"),
])
def test_an_answer_outside_its_question_is_refused(question, value, message):
    with pytest.raises(AnswerError, match=message):
        validate_answer(question, value)


def test_a_page_of_answers(project):
    s = load_study(project / "study.toml")
    assert validate_answers(s.game_questions, {"cooperative": "4"}) == {"cooperative": 4, "factors": None}
    with pytest.raises(AnswerError, match=r"unknown question id\(s\) \['rating'\]"):
        validate_answers(s.game_questions, {"cooperative": 4, "rating": 2})
    with pytest.raises(AnswerError, match="cooperative: an answer is required"):
        validate_answers(s.game_questions, {"factors": "x"})
    assert validate_answers(s.final_questions, {"experience": "Beginner"})["experience"] == "Beginner"


def test_the_outcomes_recruiting_and_attention_checks_of_the_example(project, example_data):
    s = parse_study(example_data, project / "study.toml", check_sources=False)
    assert (s.recruiting.id_param, s.recruiting.params) == ("PROLIFIC_PID", ("STUDY_ID", "SESSION_ID"))
    assert [s.outcome(o).code for o in OUTCOMES] == ["COOK2024", "COOKSCREEN", "COOKTIMEOUT", "COOKNOCONSENT",
                                                    "COOKNOPARTNER"]
    assert s.outcome("declined").text.startswith("You chose not to take part") and s.outcome("completed").text == ""
    assert (s.game.lobby_timeout_s, s.game.on_lobby_timeout) == (300.0, "end")
    assert s.public()["recruiting"] == {"id_param": "PROLIFIC_PID", "params": ["STUDY_ID", "SESSION_ID"]}
    assert "COOKSCREEN" not in json.dumps(s.public())  # codes are handed out by the flow, at the end
    with pytest.raises(KeyError, match="no outcome 'finished'"):
        s.outcome("finished")
    # without the sections: no codes, the default words, Prolific's parameter names
    bare = _set(_set(_set(example_data, "completion", {}), "recruiting", ...), "game.lobby_timeout_seconds", ...)
    b = parse_study(bare, project / "study.toml", check_sources=False)
    assert b.outcome("timed_out") == Completion(None, None, OUTCOME_TEXTS["timed_out"])
    assert b.recruiting == Recruiting() and b.game.lobby_timeout_s == 300.0
    # an attention check: a choice to the page (never the answer), checked by the flow
    d = _set(example_data, "questions.final", example_data["questions"]["final"] + [
        {"id": "check", "type": "attention", "text": "Choose Purple.", "options": ["Blue", "Purple"],
         "answer": "Purple", "on_fail": "continue"}])
    q = parse_study(d, project / "study.toml", check_sources=False).question("check")
    assert isinstance(q, AttentionQuestion) and (q.answer, q.on_fail, q.required) == ("Purple", "continue", True)
    assert q.public() == {"id": "check", "type": "choice", "text": "Choose Purple.", "options": ["Blue", "Purple"],
                          "required": True}
    assert validate_answer(q, " Blue ") == "Blue" and not q.passed("Blue") and q.passed("Purple")
    with pytest.raises(AnswerError, match="check: 'Red' is not one of the options"):
        validate_answer(q, "Red")
    with pytest.raises(AnswerError, match="check: an answer is required"):
        validate_answer(q, None)


def test_the_completion_url_fills_its_placeholders(project, example_data):
    d = _set(example_data, "completion.redirect_url", "https://x.org/done?cc={code}&p={participant}")
    c = parse_study(d, project / "study.toml", check_sources=False).completion
    assert c.url("P 1/2") == "https://x.org/done?cc=COOK2024&p=P%201%2F2"
