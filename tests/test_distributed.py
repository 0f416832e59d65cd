"""Training over several processes with ``jax.distributed``: two local CPU processes (a coordinator on
127.0.0.1, gloo collectives) train exactly like one, stop and resume across restarts, and a bad start ends every
process with one clear line in bounded time. The processes are the real ``train/selfplay.py``, started as
subprocesses with a free port, bounded by timeouts and killed on failure; the rest is in-process and fast."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from script_helpers import fails

from jaxcook.io.checkpoints import load_checkpoint, read_metadata
from jaxcook.rl import distributed
from jaxcook.rl.distributed import DistributedError, cluster_from_flags, slurm_first_host, slurm_port
from jaxcook.rl.ppo import ppo_config
from jaxcook.rl.reports import markdown_table
from jaxcook.rl.runs import duration, progress_line

ROOT = Path(__file__).resolve().parents[1]
SELFPLAY = ROOT / "train" / "selfplay.py"
TINY = ("XXPXX", "O1  S", "XXD2X", "XXXXX")
# 2 seeds x 2 updates of 8 envs x 100 steps, a checkpoint after each update; shaped rewards flow from the first
# update, so equal shaped sums mean equal trajectories; the smaller featurized62 observation compiles faster
ARGS = ["--layout", "\n".join(TINY), "--obs", "featurized62", "--num-envs", "8", "--rollout-len", "100",
        "--horizon", "100",
        "--total-env-steps", "1600", "--num-minibatches", "2", "--update-epochs", "1", "--hidden", "8",
        "--cook-time", "3", "--checkpoint-fractions", "0.5,1.0", "--chunk-updates", "1", "--seeds", "2",
        "--eval-games", "2"]
# compile-light XLA (a tiny program compiled 3x faster; every run here uses the same flags, so the same numbers)
ENV = dict(os.environ, JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1", XLA_FLAGS=" ".join((
    "--xla_cpu_multi_thread_eigen=false", "--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false",
    "--xla_llvm_disable_expensive_passes=true")))


@dataclass
class Done:
    rc: int
    out: str
    err: str
    seconds: float

    @property
    def last_error(self) -> str:
        lines = [line for line in self.err.strip().splitlines() if line.strip()]
        return lines[-1] if lines else ""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(commands: list[list[str]], timeout: float, tmp: Path, envs: list[dict] | None = None) -> list[Done]:
    """Run the commands at once (``envs``: variables added per command); each is killed (its whole process
    group) if all are not done by ``timeout``."""
    tmp.mkdir(parents=True, exist_ok=True)
    procs, t0 = [], time.monotonic()
    for i, cmd in enumerate(commands):
        out, err = open(tmp / f"{i}.out", "w+"), open(tmp / f"{i}.err", "w+")  # files: no pipe to fill up
        env = {**ENV, **(envs[i] if envs else {})}
        procs.append((subprocess.Popen(cmd, stdout=out, stderr=err, env=env, cwd=ROOT, start_new_session=True),
                      out, err))
    results, late = [], []
    for p, out, err in procs:
        try:
            p.wait(timeout=max(0.1, timeout - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            late.append(p)
        seconds = time.monotonic() - t0
        for q, *_ in procs:  # a failure or a timeout ends the others
            if late and q.poll() is None:
                os.killpg(q.pid, signal.SIGKILL)
        p.wait()
        out.seek(0)
        err.seek(0)
        results.append(Done(p.returncode, out.read(), err.read(), seconds))
        out.close()
        err.close()
    if late:
        tails = "\n---\n".join(r.err[-1500:] + r.out[-500:] for r in results)
        pytest.fail(f"{len(late)} of {len(commands)} processes still running after {timeout} s (killed):\n{tails}")
    return results


def selfplay(run_dir: Path, *extra: str) -> list[str]:
    return [sys.executable, str(SELFPLAY), *ARGS, "--run-dir", str(run_dir), *extra]


def flags(port: int, process_id: int, timeout: int = 60) -> list[str]:
    return ["--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(process_id),
            "--distributed-timeout", str(timeout)]


def pair(run_dir: Path, other_dir: Path, *extra: str) -> list[list[str]]:
    """Process 0 writes ``run_dir``; process 1 is given ``other_dir``, which must stay untouched."""
    port = free_port()
    return [selfplay(d, *extra, *flags(port, i)) for i, d in enumerate((run_dir, other_dir))]


def ok(*results: Done) -> None:
    for r in results:
        assert r.rc == 0, f"exit {r.rc}:\n{r.err[-3000:]}"


def snapshot(run_dir: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


def _leaves(tree, prefix=""):
    if isinstance(tree, dict):
        for k in sorted(tree):
            yield from _leaves(tree[k], f"{prefix}/{k}")
    else:
        yield prefix, np.asarray(tree)


def assert_same_run(one: Path, two: Path) -> None:
    """Integers (env states, keys, update counts) and returns exactly, floats (params, Adam moments, losses) to
    float tolerance; the same kept checkpoints with the same evaluations."""
    for name in ("train_state.ckpt", "metrics.ckpt"):
        a, b = dict(_leaves(load_checkpoint(one / name)[0])), dict(_leaves(load_checkpoint(two / name)[0]))
        assert a.keys() == b.keys(), name
        for key in a:
            exact = not np.issubdtype(a[key].dtype, np.floating) or key.split("/")[-1] in (
                "episode_return", "episodes", "sparse_per_game", "shaped_per_game", "env_steps", "shaping_factor")
            if exact:
                np.testing.assert_array_equal(a[key], b[key], err_msg=f"{name}{key}")
            else:
                np.testing.assert_allclose(a[key], b[key], rtol=1e-5, atol=1e-6, err_msg=f"{name}{key}")
    shaped = load_checkpoint(one / "metrics.ckpt")[0]["shaped_per_game"]
    assert np.all(np.asarray(shaped) > 0), shaped  # the comparison above saw real play, not empty games
    kept = sorted(p.name for p in (one / "population").iterdir())
    assert kept == sorted(p.name for p in (two / "population").iterdir()) == [
        "seed0_ckpt0.ckpt", "seed0_ckpt1.ckpt", "seed1_ckpt0.ckpt", "seed1_ckpt1.ckpt"]
    for name in kept:
        ma, mb = read_metadata(one / "population" / name), read_metadata(two / "population" / name)
        assert ma["eval_return_mean"] == mb["eval_return_mean"] and ma["update"] == mb["update"]
        for (k, x), (_, y) in zip(_leaves(load_checkpoint(one / "population" / name)[0]),
                                  _leaves(load_checkpoint(two / "population" / name)[0])):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6, err_msg=f"{name}{k}")


# ---- two processes


def test_two_processes_train_like_one_stop_and_resume(tmp_path, capsys):
    """One process vs two (seeds sharded across the processes' devices): the two-process run stops after update 1
    (--stop-after-updates), a one-process resume of it is refused and changes nothing, then the two processes
    resume it to the end: the same numbers as the uninterrupted one-process run, written by process 0 alone."""
    one, two, elsewhere = tmp_path / "one", tmp_path / "two", tmp_path / "process1_never_writes"
    # process 0 of the resume reuses what process 0 compiled before (JAX serves its disk cache to process 0 only)
    cache = {"JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jit"), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    ref, b0, b1 = launch([selfplay(one), *pair(two, elsewhere, "--stop-after-updates", "1")], 240, tmp_path / "1",
                         envs=[cache] * 3)
    ok(ref, b0, b1)
    assert "sharding over 2 devices (2 processes) by seeds" in b0.out and "stopped at update 1/2" in b0.out
    assert "process 1 of 2 joined" in b1.out and "[selfplay]" not in b1.out  # process 0 alone logs
    assert read_metadata(two / "train_state.ckpt")["processes"] == 2
    saved = snapshot(two)

    # a one-process resume is refused before anything runs: in this process (the same command line as a process
    # would run; a process start is seconds of import here)
    refused = fails("train/selfplay.py", [*ARGS, "--run-dir", str(two)], capsys)
    assert "saved by a run over 2 process(es), at update 1/2; resume it over 2 (this is 1)" in refused
    assert snapshot(two) == saved

    d0, d1 = launch(pair(two, elsewhere), 180, tmp_path / "3", envs=[cache] * 2)
    ok(d0, d1)
    assert f"resuming {two} at update 1/2" in d0.out and "Self-play evaluation of each kept checkpoint" in d0.out
    assert "| seed | 50% | 100% |" in d0.out and "learning_curve.png" in d0.out
    assert not elsewhere.exists()  # the run directory is process 0's; no shared filesystem needed
    assert_same_run(one, two)
    print(f"one process {ref.seconds:.0f}s; two processes: stop {b0.seconds:.0f}s, resume {d0.seconds:.0f}s")


def test_a_bad_start_ends_every_process_with_one_line(tmp_path):
    """An unreachable coordinator, a coordinator whose peer never comes, a coordinator port in use, and two
    processes with different arguments (once with flags, once started SLURM-style: srun's variables, no flags):
    each process exits 2 with one line naming the problem within the timeout, and nothing is written."""
    mismatch, port = free_port(), free_port()
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    busy_port = taken.getsockname()[1]
    slurm = [{"SLURM_JOB_ID": "7", "SLURM_STEP_NODELIST": "127.0.0.1", "SLURM_NTASKS": "2", "SLURM_PROCID": str(i),
              "SLURM_LOCALID": "0", "JAX_COORDINATOR_PORT": str(port)} for i in (0, 1)]
    commands = [
        selfplay(tmp_path / "a", *flags(free_port(), 1, timeout=3)),  # nobody listens there
        selfplay(tmp_path / "b", *flags(free_port(), 0, timeout=3)),  # process 1 never starts
        selfplay(tmp_path / "c", "--lr", "0.001", *flags(mismatch, 0, timeout=30)),
        selfplay(tmp_path / "c1", "--lr", "0.002", *flags(mismatch, 1, timeout=30)),
        selfplay(tmp_path / "d", "--seeds", "3", "--distributed-timeout", "30"),
        selfplay(tmp_path / "d1", "--seeds", "4", "--distributed-timeout", "30"),
        selfplay(tmp_path / "e", *flags(busy_port, 0, timeout=3)),
    ]
    try:
        unreachable, lonely, m0, m1, s0, s1, busy = launch(commands, 120, tmp_path / "logs",
                                                           envs=[{}] * 4 + slurm + [{}])
    finally:
        taken.close()
    for r in (unreachable, lonely, m0, m1, s0, s1, busy):
        assert r.rc == 2 and "Traceback" not in r.err, r.err[-2000:]
        assert r.last_error.startswith("selfplay.py: error: "), r.err[-2000:]
    assert "process 1 of 2: cannot reach the coordinator at 127.0.0.1:" in unreachable.last_error
    assert "within 3 s" in unreachable.last_error
    assert "process 0 of 2: the 2 processes did not all join" in lonely.last_error
    for r in (m0, m1):
        assert ("the processes disagree on the command's arguments: process 1 differs in lr (0.002 vs 0.001)"
                in r.last_error), r.last_error
    assert f"process 1 of 2 joined 127.0.0.1:{port} (slurm)" in s1.out
    for r in (s0, s1):
        assert "process 1 differs in seeds (4 vs 3)" in r.last_error, r.last_error
    assert f"process 0 of 2: port {busy_port} is in use on this host" in busy.last_error
    assert not any((tmp_path / d).exists() for d in ("a", "b", "c", "c1", "d", "d1", "e"))
    assert unreachable.seconds < 60 and lonely.seconds < 60


def test_importing_the_trainer_leaves_the_xla_backend_unstarted():
    """jax.distributed.initialize must come before the first JAX computation, so importing the training
    modules must compute nothing (a module-level jnp array anywhere below rl/ breaks multi-process runs); a
    failure names the line that started the backend."""
    code = """
import json, traceback
from jax._src import xla_bridge
started, backends = [], xla_bridge.backends
def spy(*a, **k):
    started.extend(f"{f.filename}:{f.lineno}: {f.line}" for f in traceback.extract_stack() if "/jaxcook/" in f.filename)
    return backends(*a, **k)
xla_bridge.backends = spy
import jaxcook, jaxcook.rl.runs, jaxcook.rl.fcp, jaxcook.rl.ppo_bc, jaxcook.rl.cli, jaxcook.io.cli
print(json.dumps(started[-1:]))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == [], "an import ran a JAX computation"


# ---- in-process: where a process stands, and the single-process path


def test_cluster_from_flags_and_slurm():
    assert cluster_from_flags(None, None, None, environ={}).num_processes == 1
    c = cluster_from_flags("node1:1234", 4, 3, timeout=10, environ={})
    assert (c.num_processes, c.process_id, c.host_port, c.timeout, c.source) == (4, 3, ("node1", 1234), 10, "flags")
    assert cluster_from_flags(None, 1, None, environ={}).num_processes == 1
    slurm = {"SLURM_JOB_ID": "4242", "SLURM_STEP_NODELIST": "gpu[007-010,012],big1", "SLURM_NTASKS": "5",
             "SLURM_PROCID": "2", "SLURM_LOCALID": "0"}
    c = cluster_from_flags(None, None, None, environ=slurm)
    assert (c.num_processes, c.process_id, c.coordinator, c.source) == (5, 2, f"gpu007:{slurm_port('4242')}", "slurm")
    assert slurm_port("4242") == 4242 % 4096 + 61440  # the port JAX's own SLURM detection picks
    assert cluster_from_flags(None, None, None, environ={**slurm, "JAX_COORDINATOR_PORT": "999"}).coordinator == \
        "gpu007:999"
    assert cluster_from_flags(None, 1, None, environ=slurm).num_processes == 1  # flags win over SLURM
    assert cluster_from_flags(None, None, None, environ={**slurm, "SLURM_NTASKS": "1"}).num_processes == 1
    for nodes, first in (("n1", "n1"), ("n1,n2", "n1"), ("n[3-5]", "n3"), ("a[01,07-09]-ib,b2", "a01-ib")):
        assert slurm_first_host(nodes) == first
    with pytest.raises(DistributedError, match="needs --coordinator HOST:PORT"):
        cluster_from_flags(None, 2, 0, environ={})
    with pytest.raises(DistributedError, match="--process-id must be in 0..1"):
        cluster_from_flags("h:1", 2, 2, environ={})
    with pytest.raises(DistributedError, match="HOST:PORT"):
        cluster_from_flags("h", 2, 0, environ={})


def test_one_process_helpers_are_the_identity():
    distributed.agree({"anything": 1}, "x")
    assert distributed.on_lead(lambda: {"a": 1}) == {"a": 1}
    with pytest.raises(KeyError):
        distributed.on_lead(lambda: {}["missing"])  # not a user error: raised as it is
    tree = {"w": np.arange(3.0), "n": np.int32(2)}
    back = distributed.broadcast_tree(tree)
    assert back["w"].tolist() == [0.0, 1.0, 2.0] and int(back["n"]) == 2
    assert distributed._differences({"a": 1, "b": {"c": 2}}, {"a": 1, "b": {"c": 3}}) == ["b.c (3 vs 2)"]


def test_progress_and_report_lines_say_what_they_show():
    cfg = ppo_config(num_envs=4, rollout_len=50, total_env_steps=4 * 50 * 10, num_minibatches=5)
    m = {"episode_return": np.array([[1.0, 2.5], [3.0, 4.25]]), "self_play_chance": np.array([[1.0, 0.4]] * 2)}
    line = progress_line("selfplay", 2, cfg, m, False, 1234.0, 75.0, 300.0)
    assert line.startswith("[selfplay] update 2/10 | 400/2,000 env steps | return per seed 2.5 4.2 (sparse")
    assert "self-play" in line and "1m15s elapsed, ~5m00s left" in line
    assert "40% with itself" in progress_line("fcp", 2, ppo_config(self_play_mix=(0, 100)), m, True, 1, 1, 1)
    assert duration(7300) == "2h01m"
    assert markdown_table("seed", ["50%", "100%"], [(0, [1.0, 2.0]), (1, [3.0, None])], True) == [
        "| seed | 50% | 100% |", "|---|---|---|", "| 0 | 1.0 | 2.0 |", "| 1 | 3.0 | - |", "| mean | 2.0 | 2.0 |"]
