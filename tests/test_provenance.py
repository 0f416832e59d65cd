"""jaxcook.io.provenance: the commit, dirtiness, version and time a results file records, and run configs."""

from __future__ import annotations

import datetime
import json
import subprocess
from importlib import metadata

import pytest

from jaxcook.io.provenance import git_state, provenance, run_records


def _git(root, *args):
    return subprocess.run(["git", "-C", str(root), "-c", "user.email=t@example.org", "-c", "user.name=t", *args],
                          check=True, capture_output=True, text=True).stdout.strip()


@pytest.fixture()
def repo(tmp_path):
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.txt").write_text("one\n")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-q", "-m", "first")
    return tmp_path


def test_commit_and_dirty_follow_the_checkout(repo):
    head = _git(repo, "rev-parse", "HEAD")
    assert git_state(repo) == (head, False)
    (repo / "scratch.json").write_text("{}")  # untracked (results, runs) does not make it dirty
    assert git_state(repo) == (head, False)
    (repo / "a.txt").write_text("two\n")  # a tracked file changed does
    assert git_state(repo) == (head, True)
    _git(repo, "commit", "-q", "-am", "second")
    new = _git(repo, "rev-parse", "HEAD")
    assert new != head and git_state(repo) == (new, False)


def test_outside_a_checkout_is_unknown_not_an_error(tmp_path):
    assert git_state(tmp_path / "nowhere") == (None, None)


def test_provenance_fields(repo):
    p = provenance(repo, configs={"x": 1})
    assert p["commit"] == _git(repo, "rev-parse", "HEAD") and p["dirty"] is False
    assert p["jaxcook"] == metadata.version("jaxcook")
    t = datetime.datetime.fromisoformat(p["time"])
    assert t.tzinfo is not None and abs(datetime.datetime.now(datetime.timezone.utc) - t).total_seconds() < 60
    assert p["configs"] == {"x": 1} and isinstance(p["argv"], list)
    json.dumps(p)  # it goes into results JSON as it is


def test_this_checkout_has_a_commit():
    commit, dirty = git_state()
    assert commit is None or len(commit) == 40 and isinstance(dirty, bool)


def test_run_records_read_run_json(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"config": {"gamma": 0.97, "num_envs": 16}, "seeds": [0, 1]}))
    rec = run_records({"A": run, "B": tmp_path / "missing"})
    assert rec["A"] == {"dir": str(run), "config": {"gamma": 0.97, "num_envs": 16}, "seeds": [0, 1]}
    assert rec["B"] is None
