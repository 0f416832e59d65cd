"""Shared fixtures: the human data location, compiled functions reused across tests."""

from __future__ import annotations

import atexit
import dataclasses
import os
import shutil
import tempfile
from pathlib import Path

import jax
import numpy as np
import pytest

# tests run on CPU; keep XLA from grabbing every core's worth of threads per test process, and compile for the
# suite's programs, which are tiny and compile-bound: the older loop emitters and LLVM's lowest optimisation
# level compile a PPO chunk about 2x faster (16.5 -> 8.5 s here), and without LLVM's expensive passes the zoo's
# replays take 7% less time; what the tests assert does not depend on it (the same XLA graph; only the machine
# code is less optimised, and every exact comparison is between two programs compiled alike or against
# recorded integers). Timings belong in benchmarks/.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false --xla_cpu_use_fusion_emitters=false "
                                   "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true")
jax.config.update("jax_platform_name", "cpu")
# One persistent compilation cache for the run (a fresh directory, removed at exit; set before anything
# compiles): a program compiled again, as every train_population, evaluation or `jax.jit(lambda ...)` around the
# same computation does, is read back instead of compiled anew. The same executable, so the same numbers. Under
# pytest-xdist the workers share the controller's directory (passed in the environment), so a program one worker
# compiled is read back by the other. JAXCOOK_TESTS_NO_COMPILE_CACHE=1 turns it off (to time compiles).
if not os.environ.get("JAXCOOK_TESTS_NO_COMPILE_CACHE"):
    if "JAXCOOK_TESTS_XLA_CACHE" not in os.environ:  # the controller (or a run without workers) owns it
        os.environ["JAXCOOK_TESTS_XLA_CACHE"] = tempfile.mkdtemp(prefix="jaxcook-tests-xla-")
        atexit.register(shutil.rmtree, os.environ["JAXCOOK_TESTS_XLA_CACHE"], ignore_errors=True)
    jax.config.update("jax_compilation_cache_dir", os.environ["JAXCOOK_TESTS_XLA_CACHE"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    # the scripts' own cache (jaxcook.io.cli.run_script), in the scripts the tests start as processes: this one
    os.environ["JAXCOOK_COMPILE_CACHE_DIR"] = os.environ["JAXCOOK_TESTS_XLA_CACHE"]
else:  # and none at all, never the user's ~/.cache/jaxcook/xla
    os.environ["JAXCOOK_NO_COMPILE_CACHE"] = "1"

from jaxcook.env import transition  # noqa: E402  (after the platform is set)

ROOT = Path(__file__).resolve().parents[1]

# The longest files first (pytest-xdist hands out whole files, in this order with --no-loadscope-reorder): the
# longest-first rule keeps a long file from starting last on one worker while the other sits idle. Seconds per
# file as measured on 2 cores (2026-12-23: 257 s for the chains, then 116 s down to ~25 s); the rest follow in
# collection order.
LONGEST_FIRST = ("test_chains.py", "test_ppo.py", "test_zoo.py", "test_study_browser.py", "test_bc.py",
                 "test_study_flow.py", "test_aa_agent.py", "test_batched.py", "test_distributed.py",
                 "test_web_browser.py", "test_archetypes.py", "test_study_process.py", "test_run_phases.py",
                 "test_sharding.py", "test_web_app.py", "test_env_spec.py", "test_env_api.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: a file's own order is kept
SHARED = ROOT.parent / "shared"
HUMAN_DATA = SHARED / "human_data"


def human_data_path(split: str) -> Path:
    path = HUMAN_DATA / f"clean_{split}_trials.pickle"
    if not path.exists():
        pytest.skip(f"human data not found at {path} (expected ../shared/human_data beside the project)")
    return path


# The parsed human data (about 50 s to parse both splits here), like the compile cache: one fresh directory for
# the run, owned by the controller and shared by the xdist workers; the first worker to need it parses under a
# lock while the other waits, then both read the cache.
if "JAXCOOK_TESTS_HUMAN_CACHE" not in os.environ:
    os.environ["JAXCOOK_TESTS_HUMAN_CACHE"] = tempfile.mkdtemp(prefix="jaxcook-tests-human-")
    atexit.register(shutil.rmtree, os.environ["JAXCOOK_TESTS_HUMAN_CACHE"], ignore_errors=True)


@pytest.fixture(scope="session")
def human_cache():
    """The run's human-data cache directory, filled (both splits parsed) before it is handed out."""
    import fcntl

    from jaxcook.human.data import load_human_data

    path = Path(os.environ["JAXCOOK_TESTS_HUMAN_CACHE"])
    human_data_path("train")  # skips when the data is absent
    with open(path / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            for split in ("train", "test"):
                load_human_data(split, data_dir=HUMAN_DATA, cache_dir=path)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return path


@pytest.fixture(scope="session")
def human_data(human_cache):
    """Both published splits, loaded once per session: {"train": HumanData, "test": HumanData}."""
    from jaxcook.human.data import load_human_data

    return {split: load_human_data(split, data_dir=HUMAN_DATA, cache_dir=human_cache) for split in ("train", "test")}


# ---- every recorded human transition on one padded grid: one compiled step serves all layouts and rule sets

#: the per-env step, vmapped over a batch of states: shared by the human-data tests (one compile per session)
vtransition = jax.jit(jax.vmap(transition, in_axes=(0, 0, None)))

_GRID_FILL = {"obj": 0, "soup_onions": 0, "soup_tomatoes": 0, "soup_tick": -1}  # an empty cell (as reset leaves it)


@dataclasses.dataclass
class PaddedTransitions:
    """One layout's transitions of both splits (train rows first), on the layout padded to the largest classic
    grid (PAD cells) and padded to a common row count by repeating row 0; the first ``n`` rows are the data."""

    layout: object  # jaxcook Layout, padded
    n: int
    states: dict  # numpy fields [B, ...], grids [B, H, W]
    next_states: dict
    actions: np.ndarray  # int32 [B, 2]
    rewards: np.ndarray  # float32 [B]
    split: np.ndarray  # str [n]
    row: np.ndarray  # [n] rows of the trial files


def _pad_fields(fields: dict, h: int, w: int, rows: int) -> dict:
    out = {}
    for k, v in fields.items():
        if k in _GRID_FILL:
            g = np.full((len(v), h, w), _GRID_FILL[k], v.dtype)
            g[:, : v.shape[1], : v.shape[2]] = v
            v = g
        out[k] = _pad_rows(v, rows)
    return out


def _pad_rows(v: np.ndarray, rows: int) -> np.ndarray:
    return np.concatenate([v, np.repeat(v[:1], rows - len(v), axis=0)])


@pytest.fixture(scope="session")
def human_padded(human_data):
    """{layout: PaddedTransitions} for the five classic layouts: all 91,102 rows, one array shape."""
    from jaxcook.env import CLASSIC_LAYOUTS
    from jaxcook.env.layouts import build_layout, stack_layouts

    stacked = stack_layouts([build_layout(name) for name in CLASSIC_LAYOUTS])
    h, w = stacked.shape
    per = {name: [data.layouts[name] for data in human_data.values()] for name in CLASSIC_LAYOUTS}
    rows = max(sum(len(tr.actions) for tr in trs) for trs in per.values())
    out = {}
    for i, (name, trs) in enumerate(per.items()):
        cat = lambda get, trs=trs: np.concatenate([get(tr) for tr in trs])
        out[name] = PaddedTransitions(
            layout=jax.tree.map(lambda x, i=i: x[i], stacked), n=sum(len(tr.actions) for tr in trs),
            states=_pad_fields({k: cat(lambda tr, k=k: tr.states[k]) for k in trs[0].states}, h, w, rows),
            next_states=_pad_fields({k: cat(lambda tr, k=k: tr.next_states[k]) for k in trs[0].next_states}, h, w,
                                    rows),
            actions=_pad_rows(cat(lambda tr: tr.actions), rows), rewards=_pad_rows(cat(lambda tr: tr.rewards), rows),
            split=np.concatenate([np.full(len(tr.actions), split) for split, tr in zip(human_data, trs)]),
            row=cat(lambda tr: tr.row))
    return out
