"""Capacity of the play server: N concurrent simulated players over real websockets on loopback, each with an
AI partner, at the 2019 rate (6.67 steps/s): tick lateness p50/p99, server CPU per game, messages per second.

    python benchmarks/play_server.py                               # PPO partner, N = 25 .. 1000
    python benchmarks/play_server.py --partner aa --levels 200 1000
    python benchmarks/play_server.py --partner runs/selfplay_cramped_room   # a trained agent

The server is ``eval/play_server.py`` in its own process; the players are asyncio websocket clients in this
process (so both share the machine's cores: the numbers include the load of the players). Each player starts
a game from the page's API (``POST /api/play``), says hello and then behaves like a person: a key every few
ticks (about 2.5 keys per second). The partner is an untrained network of the default training size
(featurized96 MLP 128x128, as ``train/selfplay.py`` trains) unless ``--partner`` names a real one; ``aa`` is an
AA agent of 4 such cooperative models. For each N: start N games, wait until all play, measure a window of
``--window`` seconds from the server's own counters (admin stats) and its process CPU time, then end them.

overcooked-demo's design limit is MAX_GAMES = 10 (one thread and one policy call per game).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import jax
import jax.numpy as jnp
import websockets

try:  # the players' event loop (uvloop comes with flax; the server's uvicorn uses it too)
    import uvloop
except ImportError:  # pragma: no cover
    uvloop = None

from jaxcook.agents.networks import make_network
from jaxcook.env.spec import EnvSpec
from jaxcook.io.checkpoints import save_checkpoint
from jaxcook.io.cli import positive_float, positive_int, run_script

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "play_server.json"


def _untrained_partner(root: Path, kind: str) -> str:
    """A PPO checkpoint (or an AA agent of 4 of them) of the default training size, untrained."""
    obs = "featurized96"
    spec = EnvSpec("cramped_room", obs=obs)
    dim = int(spec.env().reset(jax.random.PRNGKey(0), spec.params())[0].shape[-1])
    net = make_network("mlp", hidden=(128, 128))

    def ckpt(path: Path, seed: int) -> Path:
        params = net.init(jax.random.PRNGKey(seed), jnp.zeros((1, dim), jnp.float32))
        return save_checkpoint(path, params, {"kind": "selfplay", "layout": "cramped_room", "rules": "2019",
                                              "obs": obs, "network": "mlp", "hidden": [128, 128],
                                              "config": {"horizon": 400}, "env_steps": 0})

    if kind == "ppo":
        return str(ckpt(root / "ppo.ckpt", 0))
    models = [ckpt(root / f"coop{k}.ckpt", k) for k in range(4)]
    arche = [[6.0, 2.0, 1.0, 3.0], [1.0, 6.0, 4.0, 1.0], [3.0, 1.0, 6.0, 2.0], [2.0, 3.0, 2.0, 6.0]]
    coop = root / "coop.json"
    coop.write_text(json.dumps({"archetypes": arche, "models": [{"model": str(m)} for m in models]}))
    return str(coop)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process and all its threads (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def player(client: httpx.AsyncClient, ws_url: str, stop: asyncio.Event, counts: dict, rng: random.Random):
    r = await client.post("/api/play", json={"partner": "bot"})
    r.raise_for_status()
    token = r.json()["token"]
    async with websockets.connect(ws_url, max_size=2**16, ping_interval=None, compression=None) as ws:
        await ws.send(json.dumps({"type": "hello", "token": token}))
        while not stop.is_set():
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except asyncio.TimeoutError:
                continue
            counts["received"] += 1
            if msg.startswith('{"type":"state"'):
                counts["states"] += 1
                if rng.random() < 0.37:  # ~2.5 keys per second at 6.67 ticks per second
                    await ws.send('{"type":"key","action":%d,"t":%.1f}' % (rng.randrange(6), time.time() * 1000))
                    counts["sent"] += 1
            elif msg.startswith('{"type":"over"'):
                counts["over"] += 1
                return


async def level(url: str, admin: dict, n: int, window: float, pid: int, log) -> dict:
    stop = asyncio.Event()
    counts = {"received": 0, "states": 0, "sent": 0, "over": 0}
    rng = random.Random(n)
    limits = httpx.Limits(max_connections=32)
    async with httpx.AsyncClient(base_url=url, limits=limits, timeout=120) as players, \
            httpx.AsyncClient(base_url=url, timeout=30) as client:
        tasks = []
        for i in range(n):
            tasks.append(asyncio.ensure_future(player(players, url.replace("http", "ws") + "/ws", stop, counts, rng)))
            if i % 50 == 49:
                await asyncio.sleep(0.05)
        t0 = time.time()
        while True:
            s = (await client.get("/api/admin/stats", headers=admin)).json()
            playing = s["games"]["playing"]
            if playing >= n:
                break
            if time.time() - t0 > 120:  # the server cannot take them all in: measure what did start
                log(f"N={n}: only {playing} games started within 120 s; measuring those")
                break
            failed = [t for t in tasks if t.done() and not t.cancelled() and t.exception()]
            if len(failed) > n // 10:
                raise RuntimeError(f"{len(failed)} players failed, e.g. {failed[0].exception()!r}")
            await asyncio.sleep(0.5)
        await asyncio.sleep(3.0)  # settle
        await client.get("/api/admin/stats?reset=1", headers=admin)
        cpu0, c0, w0 = cpu_seconds(pid), dict(counts), time.time()
        load0 = os.getloadavg()[0]
        await asyncio.sleep(window)
        s = (await client.get("/api/admin/stats", headers=admin)).json()
        cpu1, c1, w1 = cpu_seconds(pid), dict(counts), time.time()
        stop.set()
        await asyncio.wait(tasks, timeout=60)
        for t in tasks:
            t.cancel()
        elapsed = w1 - w0
        cpu = cpu1 - cpu0
        (loop,) = s["loops"].values()
        row = {"games": n, "window_s": round(elapsed, 2), "playing": s["games"]["playing"],
               "players_failed": sum(1 for t in tasks if t.done() and not t.cancelled() and t.exception()),
               "tick_lateness_ms_p50": round(loop["lateness_ms"]["p50"], 3),
               "tick_lateness_ms_p99": round(loop["lateness_ms"]["p99"], 3),
               "tick_lateness_ms_max": round(loop["lateness_ms"]["max"], 3), "missed_ticks": loop["missed"],
               "batch_capacity": loop["capacity"], "step_ms_p50": round(loop["step_ms_p50"], 3),
               "commit_ms_p50": round(loop["commit_ms_p50"], 3), "send_ms_p50": round(loop["send_ms_p50"], 3),
               "tick_ms_p50": round(loop["tick_ms_p50"], 3), "tick_ms_p99": round(loop["tick_ms_p99"], 3),
               "tick_ms_max": round(loop["tick_ms_max"], 3),
               "step_ms_p99": round(loop["step_ms_p99"], 3), "commit_ms_p99": round(loop["commit_ms_p99"], 3),
               "gc": s["gc"],
               "server_cpu_cores": round(cpu / elapsed, 3),
               "server_cpu_ms_per_game_per_s": round(1e3 * cpu / elapsed / n, 3),
               "messages_per_s": round((s["messages_in"] + s["messages_out"]) / elapsed, 1),
               "messages_in_per_s": round(s["messages_in"] / elapsed, 1),
               "messages_out_per_s": round(s["messages_out"] / elapsed, 1),
               "client_states_per_s": round((c1["states"] - c0["states"]) / elapsed, 1),
               "load_avg_1m": [round(load0, 2), round(os.getloadavg()[0], 2)]}
        log(f"N={n:5d}  lateness p50 {row['tick_lateness_ms_p50']:6.2f} ms  p99 {row['tick_lateness_ms_p99']:6.2f} ms"
            f"  missed {row['missed_ticks']}  server CPU {row['server_cpu_cores']:.2f} cores "
            f"({row['server_cpu_ms_per_game_per_s']:.2f} ms/s per game)  {row['messages_per_s']:8.0f} msg/s  "
            f"step {row['step_ms_p50']:.2f} ms  commit {row['commit_ms_p50']:.2f} ms  send {row['send_ms_p50']:.2f} ms"
            f"  tick p50/p99/max {row['tick_ms_p50']:.1f}/{row['tick_ms_p99']:.1f}/{row['tick_ms_max']:.1f} ms"
            f"  gc {s['gc']}")
        await asyncio.sleep(2.0)  # the ended games leave the batch
        return row


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--partner", default="ppo", help="'ppo' or 'aa' (untrained, default sizes), or a spec for "
                   "eval/play_server.py --partner (default: %(default)s)")
    p.add_argument("--levels", type=positive_int, nargs="+", default=[25, 100, 200, 500, 1000],
                   help="numbers of concurrent games (default: %(default)s)")
    p.add_argument("--window", type=positive_float, default=15.0, help="seconds measured per level")
    p.add_argument("--tick-hz", type=positive_float, default=6.67)
    p.add_argument("--nice", type=int, default=0, help="the server's nice value (default: %(default)s; < 0 needs root: "
                   "a priority a dedicated deployment could give it)")
    p.add_argument("--ws", default="websockets-sansio",
                   help="the server's websocket implementation (eval/play_server.py --ws; default: %(default)s)")
    p.add_argument("--out", default=str(RESULTS), help="results JSON (default: %(default)s); the run is merged in "
                   "under its partner's name")
    a = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="jaxcook-bench-"))
    spec = _untrained_partner(tmp, a.partner) if a.partner in ("ppo", "aa") else a.partner
    port = 8900 + os.getpid() % 500
    token = "b" * 32
    biggest = max(a.levels)
    buckets = sorted({b for b in (8, 32, 128, 512, 1024, 2048) if b < biggest} | {next(
        b for b in (8, 32, 128, 512, 1024, 2048, 4096) if b >= biggest)})
    cmd = [sys.executable, str(ROOT / "eval" / "play_server.py"), "--partner", f"bot={spec}", "--port", str(port),
           "--db", str(tmp / "games.sqlite"), "--tick-hz", str(a.tick_hz), "--seconds", "3600", "--countdown", "0",
           "--on-disconnect", "end", "--buckets", ",".join(map(str, buckets)), "--log-level", "warning",
           "--ws", a.ws]
    print("server:", " ".join(cmd[1:]), flush=True)
    env = dict(os.environ, JAXCOOK_ADMIN_TOKEN=token, PYTHONUNBUFFERED="1")
    if a.nice:
        cmd = ["nice", "-n", str(a.nice)] + cmd
    server = subprocess.Popen(cmd, cwd=ROOT, env=env)
    url = f"http://127.0.0.1:{port}"
    admin = {"authorization": f"Bearer {token}"}
    rows = []
    try:
        t0 = time.time()
        while True:  # wait until every bucket is compiled
            try:
                s = httpx.get(f"{url}/api/admin/stats", headers=admin, timeout=5).json()
                if set(buckets) <= set(s["compiled"]):
                    break
            except httpx.HTTPError:
                pass
            if server.poll() is not None:
                raise RuntimeError(f"the server exited ({server.returncode})")
            if time.time() - t0 > 600:
                raise RuntimeError("the server did not compile its buckets in 10 minutes")
            time.sleep(1.0)
        print(f"server ready, buckets {buckets} compiled in {time.time() - t0:.0f}s "
              f"({ {k: round(v, 1) for k, v in s['compile_seconds'].items()} })", flush=True)
        for n in a.levels:
            coro = level(url, admin, n, a.window, server.pid, lambda m: print(m, flush=True))
            rows.append(uvloop.run(coro) if uvloop is not None else asyncio.run(coro))
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
    out = Path(a.out)
    results = json.loads(out.read_text()) if out.exists() else {}
    results[a.partner if a.partner in ("ppo", "aa") else "custom"] = {
        "command": "python benchmarks/play_server.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "partner": a.partner, "tick_hz": a.tick_hz, "ws": a.ws, "nice": a.nice, "cpus": os.cpu_count(),
        "python": sys.version.split()[0],
        "jax": jax.__version__, "when": time.strftime("%Y-%m-%d %H:%M"), "levels": rows,
        "note": "server and simulated players share the machine; overcooked-demo's design limit: MAX_GAMES = 10"}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"-> {out}")


if __name__ == "__main__":
    run_script(main, compile_cache=False)  # it times compiles
