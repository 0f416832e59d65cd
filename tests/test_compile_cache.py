"""The scripts' persistent compilation cache (``jaxcook.io.cli.run_script``): where it lives, the opt-outs, that a
second process reads what the first wrote, and that a cache JAX already has (the suite's own) is kept."""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import pytest

from jaxcook.io import cli

_KEYS = ("jax_compilation_cache_dir", "jax_enable_compilation_cache", "jax_persistent_cache_min_compile_time_secs")


@pytest.fixture
def jax_cache_config():
    """The suite's own cache settings, put back after the test (it changes them in this process)."""
    saved = {k: getattr(jax.config, k) for k in _KEYS}
    yield
    for k, v in saved.items():
        jax.config.update(k, v)


def test_the_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(cli.COMPILE_CACHE_DIR_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cli.compile_cache_dir() == tmp_path / "xdg" / "jaxcook" / "xla"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cli.compile_cache_dir() == tmp_path / "home" / ".cache" / "jaxcook" / "xla"
    monkeypatch.setenv(cli.COMPILE_CACHE_DIR_ENV, str(tmp_path / "mine"))
    assert cli.compile_cache_dir() == tmp_path / "mine"


def test_switches(monkeypatch, tmp_path, jax_cache_config):
    monkeypatch.setenv(cli.COMPILE_CACHE_DIR_ENV, str(tmp_path / "c"))
    monkeypatch.delenv(cli.NO_COMPILE_CACHE_ENV, raising=False)
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", "/somewhere/given")
    assert cli.enable_compile_cache() == __import__("pathlib").Path("/somewhere/given")  # a given cache is kept
    jax.config.update("jax_compilation_cache_dir", None)
    monkeypatch.setenv(cli.NO_COMPILE_CACHE_ENV, "1")
    assert cli.enable_compile_cache() is None and jax.config.jax_compilation_cache_dir is None
    monkeypatch.setenv(cli.NO_COMPILE_CACHE_ENV, "0")  # "0" is not a yes
    assert cli.enable_compile_cache() == tmp_path / "c" and (tmp_path / "c").is_dir()
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "c")
    seen = []
    cli.run_script(seen.append, ["--seeds", "2", cli.NO_COMPILE_CACHE_FLAG])  # the flag is taken out of argv
    assert seen == [["--seeds", "2"]] and jax.config.jax_enable_compilation_cache is False


_SCRIPT = """
import sys, jax, jax.numpy as jnp
from jaxcook.io.cli import run_script
hits = []
jax.monitoring.register_event_listener(lambda name, **kw: hits.append(name) if name.endswith("cache_hits") else None)
def main(argv):
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)  # this tiny program too
    jax.block_until_ready(jax.jit(lambda x: jnp.sin(x) * 3 + 1)(jnp.arange(7.0)))
    print("hits", len(hits))
run_script(main)
"""


def test_a_second_process_reads_what_the_first_wrote(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAXCOOK_", "JAX_"))}
    env[cli.COMPILE_CACHE_DIR_ENV] = str(tmp_path / "cache")

    def run(*args):
        r = subprocess.run([sys.executable, "-c", _SCRIPT, *args], env=env, capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        files = sorted(p.name for p in (tmp_path / "cache").glob("*")) if (tmp_path / "cache").exists() else []
        return files, int(r.stdout.split("hits")[-1])

    assert run(cli.NO_COMPILE_CACHE_FLAG) == ([], 0)
    first, hits = run()
    assert first and hits == 0, "nothing was written to the cache"
    again, hits = run()
    assert again == first and hits >= 1  # read back, nothing added
