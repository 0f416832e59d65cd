"""The server as users start it: ``eval/play_server.py`` in a subprocess. Killed with SIGKILL mid-game, it
keeps every tick committed before the kill (and every state a browser was shown was committed first); bad
arguments end with one line naming them and exit status 2. (``start_server`` is how test_web_browser.py restarts
the server under an open page, floods it and stops it with Ctrl-C.)"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import urllib.request
from pathlib import Path

from script_helpers import fails
from test_web_helpers import free_port, wait_until
from websockets.sync.client import connect

from jaxcook.web.app import is_loopback

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "eval" / "play_server.py"


def _get(url: str, data: bytes | None = None) -> dict:
    req = urllib.request.Request(url, data=data, headers={"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=5) as r:
        return json.loads(r.read())


def _up(url: str) -> bool:
    try:
        return bool(_get(f"{url}/api/menu"))
    except OSError:
        return False


def _env() -> dict:
    env = dict(os.environ, JAXCOOK_ADMIN_TOKEN="t" * 32, PYTHONUNBUFFERED="1")
    if os.environ.get("JAXCOOK_TESTS_XLA_CACHE"):  # the session's compile cache: a restart compiles nothing
        env["JAX_COMPILATION_CACHE_DIR"] = os.environ["JAXCOOK_TESTS_XLA_CACHE"]
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"
    return env


def start_server(port: int, db: Path, *args: str) -> tuple[subprocess.Popen, str]:
    """``eval/play_server.py`` with a random partner on ``port``, once it answers: (process, url)."""
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "--partner", "random", "--port", str(port), "--db", str(db),
                             "--buckets", "4", *args], cwd=ROOT, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until(lambda: _up(url) or proc.poll() is not None, timeout=120, what="the server", every=0.2)
    except BaseException:  # never leave a server behind
        proc.kill()
        proc.wait()
        raise
    if proc.poll() is not None:
        raise AssertionError(f"the play server exited: {proc.stdout.read()}")
    return proc, url


def stop_server(proc: subprocess.Popen, sig=signal.SIGINT) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def test_a_server_killed_with_sigkill_keeps_every_committed_tick(tmp_path):
    port, db = free_port(), tmp_path / "games.sqlite"
    env = dict(os.environ, JAXCOOK_ADMIN_TOKEN="t" * 32, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "--partner", "random", "--port", str(port), "--db", str(db),
                             "--tick-hz", "30", "--seconds", "60", "--countdown", "0", "--buckets", "4"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until(lambda: _up(url) or proc.poll() is not None, timeout=120, what="the server", every=0.2)
        assert proc.poll() is None, proc.stdout.read()
        play = _get(f"{url}/api/play", json.dumps({"partner": "random"}).encode())
        seen = {}
        with connect(f"ws://127.0.0.1:{port}/ws") as ws:
            ws.send(json.dumps({"type": "hello", "token": play["token"]}))
            while len(seen) < 45:
                m = json.loads(ws.recv(timeout=10))
                if m["type"] == "state":
                    seen[m["step"]] = json.dumps(m["state"], separators=(",", ":"))
                    ws.send(json.dumps({"type": "key", "action": m["step"] % 6}))
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    con = sqlite3.connect(db)  # the WAL is replayed on open: what was committed is there
    rows = con.execute("SELECT step, state FROM ticks WHERE game = ? ORDER BY step", (play["game"],)).fetchall()
    status = con.execute("SELECT status FROM games WHERE id = ?", (play["game"],)).fetchone()[0]
    con.close()
    steps = [r[0] for r in rows]
    assert steps == list(range(len(steps))) and len(steps) >= max(seen)  # contiguous, nothing lost
    recorded = dict(rows)
    # a state is shown only after its tick committed: each one the client saw is the next row's state
    for step, text in seen.items():
        if step < len(steps):
            assert recorded[step] == text
    assert status == "playing"  # it never got to end: the ticks are there all the same


def test_bad_arguments_end_with_one_line_and_status_2(capsys):
    """A real process for a partner that is not there (the error found after the imports), the CLI edge in this
    process for a malformed flag (the same one line)."""
    r = subprocess.run([sys.executable, str(SCRIPT), "--partner", "runs/does/not/exist"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "--partner runs/does/not/exist: no such file or directory" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    line = fails("eval/play_server.py", ["--port", "eighty"], capsys, one_line=True)
    assert "argument --port: expected an integer >= 0, got 'eighty'" in line


def test_the_server_binds_loopback_unless_told():
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import play_server
    finally:
        sys.path.remove(str(SCRIPT.parent))
    a = play_server.parser().parse_args([])
    assert a.host == "127.0.0.1" and a.tick_hz == 6.67 and a.on_disconnect == "pause"
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")

