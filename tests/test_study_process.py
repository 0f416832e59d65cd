"""The study server as a researcher starts it (``eval/study_server.py`` in a subprocess): it refuses to start
without an admin token, on an open address without TLS, or with a bad study file; killed with SIGKILL
mid-game, it keeps every committed tick and answer, and after a restart the participant resumes at the same
stage with the interrupted game marked."""

from __future__ import annotations

import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from study_helpers import ADMIN, write_study
from test_web_helpers import free_port, wait_until
from websockets.sync.client import connect

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "eval" / "study_server.py"


def _env(token: bool = True) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "JAXCOOK_ADMIN_TOKEN"}
    if token:
        env["JAXCOOK_ADMIN_TOKEN"] = ADMIN
    if os.environ.get("JAXCOOK_TESTS_XLA_CACHE"):  # the session's compile cache: a restart compiles nothing
        env["JAX_COMPILATION_CACHE_DIR"] = os.environ["JAXCOOK_TESTS_XLA_CACHE"]
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"
    return env


def _run(args, token=True):
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env=_env(token))


def _script():
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import study_server
    finally:
        sys.path.remove(str(SCRIPT.parent))
    return study_server


def test_the_server_refuses_to_start_without_a_token_an_open_bind_without_tls_or_a_bad_file(tmp_path, monkeypatch):
    study = write_study(tmp_path)
    db = tmp_path / "s.sqlite"
    # as a researcher meets it: one line, exit status 2, nothing created
    r = _run(["--study", str(study), "--db", str(db)], token=False)
    assert r.returncode == 2 and "the admin token must be set" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    # the other refusals in-process (the same main; run_script turns each into that one line)
    from jaxcook.study.config import StudyError

    monkeypatch.setenv("JAXCOOK_ADMIN_TOKEN", ADMIN)
    bad = tmp_path / "bad.toml"
    bad.write_text(study.read_text().replace('label = "Green partner"', 'label = "Self-play partner"'))
    short = tmp_path / "short_token"
    short.write_text("abc")
    cases = [
        (["--host", "0.0.0.0"], "--host 0.0.0.0 exposes the study to the network without TLS"),
        (["--ssl-certfile", str(tmp_path / "no.pem")], "--ssl-certfile and --ssl-keyfile go together"),
        (["--admin-token-file", str(short)], "the admin token must be 16+ characters"),
        (["--admin-token-file", str(tmp_path / "missing")], "--admin-token-file"),
    ]
    for args, message in cases:
        with pytest.raises(ValueError, match=re.escape(message)):
            _script().main(["--study", str(study), "--db", str(db), *args])
    with pytest.raises(StudyError, match=re.escape("agents[1].label: 'Self-play partner' gives an agent away")):
        _script().main(["--study", str(bad), "--db", str(db)])
    assert not db.exists()  # refused before anything was created


def _start(study: Path, db: Path, port: int, *args: str, tls=None):
    """``eval/study_server.py`` on ``port`` (more ``args``; ``tls``: an SSL context trusting its certificate,
    for a server given ``--ssl-certfile``), once it answers: (process, url)."""
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "--study", str(study), "--db", str(db), "--port", str(port),
                             "--buckets", "8", "--countdown", "0.1", *args], cwd=ROOT, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"{'https' if tls else 'http'}://127.0.0.1:{port}"

    def up():
        if proc.poll() is not None:
            raise AssertionError(f"the study server exited: {proc.stdout.read()}")
        try:
            urllib.request.urlopen(f"{url}/api/study", timeout=1, context=tls)
            return True
        except (urllib.error.URLError, ConnectionError):
            return False

    try:
        wait_until(up, timeout=180, what="the study server to start", every=0.2)
    except BaseException:  # never leave a server behind
        proc.kill()
        proc.wait()
        raise
    return proc, url


def _call(url: str, path: str, token: str | None = None, body: dict | None = None) -> dict:
    req = urllib.request.Request(url + path, data=None if body is None else json.dumps(body).encode(),
                                 headers={"content-type": "application/json",
                                          **({"authorization": f"Bearer {token}"} if token else {})})
    with urllib.request.urlopen(req, timeout=10) as r:
        return json.loads(r.read())


def test_a_study_server_killed_mid_game_resumes_its_participant_after_a_restart(tmp_path):
    study = write_study(tmp_path, steps=2000, tick_hz=30.0, practice_min=0)
    db = tmp_path / "study.sqlite"
    port = free_port()
    proc, url = _start(study, db, port)
    try:
        c = _call(url, "/api/study/consent", body={"consent": True})
        token = c["token"]
        st = _call(url, "/api/study/next", token, {"stage": 1})          # instructions -> practice
        st = _call(url, "/api/study/next", token, {"stage": st["stage"]})  # ready (no practice needed)
        assert st["kind"] == "game"
        st = _call(url, "/api/study/game", token, {"stage": st["stage"]})
        gid, stage = st["game"]["id"], st["stage"]
        with connect(url.replace("http", "ws") + "/ws", max_size=2**20) as ws:
            ws.send(json.dumps({"type": "hello", "token": st["game"]["token"]}))
            seen = 0
            while seen < 15:
                m = json.loads(ws.recv(timeout=30))
                if m["type"] == "state":
                    seen = max(seen, m["step"])
                    ws.send(json.dumps({"type": "key", "action": 2, "t": time.time() * 1000}))
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    con = sqlite3.connect(db)
    committed = con.execute("SELECT COUNT(*) FROM ticks WHERE game = ?", (gid,)).fetchone()[0]
    assert committed >= 15
    assert con.execute("SELECT status FROM study_games WHERE game = ?", (gid,)).fetchone()[0] == "live"
    con.close()
    proc, url = _start(study, db, port)  # the same database: everyone resumes
    try:
        st = _call(url, "/api/study/state", token)
        assert st["stage"] == stage and st["kind"] == "game" and st["interrupted"] == 1 and st["game"] is None
        st = _call(url, "/api/study/game", token, {"stage": stage})  # "replay": the game again
        assert st["attempt"] == 2 and st["game"]["id"] != gid
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    con = sqlite3.connect(db)
    status, reason, steps = con.execute("SELECT status, end_reason, steps FROM games WHERE id = ?", (gid,)).fetchone()
    assert (status, reason, steps) == ("aborted", "server restarted", committed)  # its ticks, all kept
    assert con.execute("SELECT COUNT(*) FROM ticks WHERE game = ?", (gid,)).fetchone()[0] == committed
    assert con.execute("SELECT status FROM study_games WHERE game = ?", (gid,)).fetchone()[0] == "interrupted"
    con.close()


@pytest.mark.parametrize("host, tls, public, ok", [("127.0.0.1", False, False, True), ("0.0.0.0", False, False, False),
                                                   ("0.0.0.0", False, True, True), ("::1", False, False, True)])
def test_the_bind_rule(host, tls, public, ok, tmp_path):
    study_server = _script()
    if ok:
        assert study_server.check_bind(host, None, None, public) is False
    else:
        with pytest.raises(ValueError, match="without TLS"):
            study_server.check_bind(host, None, None, public)
    cert, key = tmp_path / "c.pem", tmp_path / "k.pem"
    cert.write_text("x")
    key.write_text("x")
    assert study_server.check_bind("0.0.0.0", str(cert), str(key), False) is True


def test_the_proxy_configs_in_the_docs_forward_what_the_server_checks():
    """docs/deploy: Caddy and nginx send the server's default loopback port what it checks: the public name as
    Host (the one the command in their header passes as --public-origin), the websocket's upgrade; nginx
    answers no other name."""
    from urllib.parse import urlsplit

    from jaxcook.web.server import check_public_origin

    caddy = (ROOT / "docs/deploy/Caddyfile").read_text()
    nginx = (ROOT / "docs/deploy/nginx.conf").read_text()
    port = _script().parser().parse_args(["--study", "s.toml", "--db", "s.sqlite"]).port
    assert f"reverse_proxy 127.0.0.1:{port}" in caddy and f"proxy_pass http://127.0.0.1:{port};" in nginx
    for text in (caddy, nginx):
        (origin,) = set(re.findall(r"--public-origin (\S+)", text))
        assert check_public_origin(origin) == origin
        host = urlsplit(origin).hostname
        assert re.search(rf"^{re.escape(host)} \{{", caddy, re.M) and f"server_name {host};" in nginx
    for line in ("proxy_set_header Host $host;", "proxy_set_header Upgrade $http_upgrade;",
                 "proxy_set_header Connection $connection_upgrade;", "listen 443 ssl default_server;",
                 "ssl_reject_handshake on;", "proxy_http_version 1.1;"):
        assert line in nginx, line
