"""Shared fixtures: the human data location, compiled functions reused across tests."""

from __future__ import annotations

import os
from pathlib import Path

import jax
import pytest

# tests run on CPU; keep XLA from grabbing every core's worth of threads per test process
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
jax.config.update("jax_platform_name", "cpu")

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
HUMAN_DATA = SHARED / "human_data"


def human_data_path(split: str) -> Path:
    path = HUMAN_DATA / f"clean_{split}_trials.pickle"
    if not path.exists():
        pytest.skip(f"human data not found at {path} (expected ../shared/human_data beside the project)")
    return path


@pytest.fixture(scope="session")
def human_cache(tmp_path_factory):
    """A fresh cache directory shared by the session: the first load parses, later loads hit the cache."""
    return tmp_path_factory.mktemp("human_cache")


@pytest.fixture(scope="session")
def human_data(human_cache):
    """Both published splits, loaded (and cached) once per session: {"train": HumanData, "test": HumanData}."""
    from jaxcook.human.data import load_human_data

    human_data_path("train")  # skips when the data is absent
    return {split: load_human_data(split, data_dir=HUMAN_DATA, cache_dir=human_cache) for split in ("train", "test")}
