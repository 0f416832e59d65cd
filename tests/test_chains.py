"""Each study's commands, as its docs page writes them, run in order on tiny budgets: every command's output is
where the next command looks for its input.

The commands are read from the first code block under "## Commands" of ``docs/trainer.md``, ``docs/aa_study.md``
and ``docs/styles_study.md`` (so a docs edit that breaks a chain fails here). Each runs in-process through its
script's ``main`` in one scratch working directory shared by the chains in this file's order (the trainer's and
the style study's chains reuse the AA chain's finished runs, as a user's would; alone, each trains its own), with
flags appended that shrink its budget (argparse keeps the last value). A shell ``for`` loop runs its first value
only. One persistent compilation cache serves the chains: the same PPO program is compiled
once.
"""

from __future__ import annotations

import json
import re
import shlex
import sys
import time
from pathlib import Path

import jax
import pytest
from script_helpers import load_script

REPO = Path(__file__).resolve().parents[1]

# 4 updates of 4 envs x 50 steps (so the 4 kept checkpoints differ), 100-step games, 2 seeds wherever a command
# trains several: runs of one shape compile one program, which the persistent cache then serves
PPO = ["--num-envs", "4", "--rollout-len", "50", "--total-env-steps", "800", "--num-minibatches", "2",
       "--hidden", "16,16", "--chunk-updates", "4", "--horizon", "100"]
TINY = {  # appended to every command of that script
    "train/fcp.py": [*PPO, "--seeds", "2", "--fcp-envs", "8", "--fcp-env-steps", "400", "--eval-games", "4"],
    "train/selfplay.py": [*PPO, "--seeds", "2", "--eval-games", "4"],
    "train/ppo_bc.py": [*PPO, "--seeds", "2"],
    "train/coop.py": PPO,
    "train/biased.py": [*PPO, "--num-envs", "8", "--seeds", "2"],  # envs: a multiple of the 8-member population
    "train/ppo_styles.py": [*PPO, "--seeds", "1"],
    "train/bc.py": ["--epochs", "1", "--eval-games", "1"],
    "train/bc_styles.py": ["--epochs", "1", "--no-loo"],
    "eval/crossplay.py": ["--games", "1"],
    "eval/aa_study.py": ["--games", "1", "--rules", "mix", "--weight-games", "2", "--near-games", "2"],
    "eval/aa_study_sets.py": [],
    "eval/styles_study.py": ["--games", "1"],
    "cluster/playdata.py": ["--games", "2"],
    "cluster/archetypes.py": ["--k-max", "3", "--restarts", "1"],
    "cluster/features.py": [],
    "cluster/styles.py": ["--sizes", "3-3", "--ks", "3-3", "--pca", "2", "--restarts", "2"],
}


def chain(page: str) -> list[str]:
    """The first code block under the page's "## Commands" heading, one command per line."""
    text = (REPO / "docs" / page).read_text()
    assert "\n## Commands" in text, f"docs/{page} has no '## Commands' section"
    lines, started = [], False
    for line in text.split("\n## Commands", 1)[1].splitlines()[1:]:
        if line.startswith("    ") and line.strip():
            started = True
            lines.append(line.strip())
        elif started:
            break
    assert lines, f"docs/{page}: no command block under '## Commands'"
    return lines


def expand(line: str) -> list[list[str]]:
    """argv lists of one command line; ``for V in a b; do BODY; done`` runs BODY with its first value."""
    m = re.fullmatch(r"for (\w+) in ([^;]+); do (.*); done(\s+#.*)?", line)
    if m:
        var, values, body = m.group(1), m.group(2).split(), m.group(3)
        return expand(body.replace(f"${var}", values[0]))
    argv = shlex.split(line, comments=True)
    assert argv[0] == "python", line
    return [argv[1:]]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory, human_cache):
    """One scratch project directory for the chains, with the human-data cache of the session and a persistent
    compilation cache (restored afterwards)."""
    saved = {k: getattr(jax.config, k) for k in ("jax_compilation_cache_dir",
                                                 "jax_persistent_cache_min_compile_time_secs")}
    jax.config.update("jax_compilation_cache_dir", str(tmp_path_factory.mktemp("xla_cache")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    yield tmp_path_factory.mktemp("chains")
    for k, v in saved.items():
        jax.config.update(k, v)


def run_chain(page: str, workdir: Path, monkeypatch, human_cache) -> list[str]:
    monkeypatch.chdir(workdir)
    cache = workdir / ".cache"  # JAXCOOK_CACHE/human_data is the session's parsed human data
    if not cache.exists():
        cache.mkdir()
        (cache / "human_data").symlink_to(human_cache, target_is_directory=True)
    monkeypatch.setenv("JAXCOOK_CACHE", str(cache))
    ran = []
    for line in chain(page):
        for argv in expand(line):
            script, args = argv[0], argv[1:]
            assert script in TINY, f"docs/{page}: {script} has no tiny budget in this test (add one to TINY)"
            t0 = time.perf_counter()
            try:
                load_script(script).main([*args, *TINY[script]])
            except SystemExit as e:  # a script that stops with a message is a broken chain
                pytest.fail(f"docs/{page}: `{line}` stopped: {e}")
            ran.append(script)
            print(f"[chain {page}] {time.perf_counter() - t0:6.1f}s  {' '.join(argv)}", file=sys.__stderr__)
    return ran


@pytest.mark.slow
def test_aa_study_chain(workdir, monkeypatch, human_cache):
    run_chain("aa_study.md", workdir, monkeypatch, human_cache)
    arch = json.loads((workdir / "results/archetypes/cramped_room/archetypes.json").read_text())
    coop = json.loads((workdir / "runs/coop_cramped_room/coop.json").read_text())
    assert arch["k"] == 3 and [m["name"] for m in coop["models"]] == ["archetype0", "archetype1", "archetype2", "human"]
    assert len(coop["archetypes"]) == 4 and coop["human_archetype"] == 3  # the human model has its archetype
    stays = coop["archetype_stays"]  # the fifth alignment feature: the population's archetypes share its mean
    assert len(stays) == 4 and stays[0] == stays[1] == stays[2] and min(stays) >= 0
    assert all(m["pool"]["bc"] == 0 for m in coop["models"][:3]) and coop["models"][3]["pool"]["bc"] > 0
    for name in ("aa_study_heldout800", "aa_study_heldout900"):
        study = json.loads((workdir / "results" / name / "aa_study.json").read_text())
        assert {"held-out seeds", "near archetypes", "H_proxy", "biased (HSP)"} <= set(study["groups"])
        assert set(study["diagnosis"]) == set(study["groups"])  # each model alone and the oracle, per group
    sets = json.loads((workdir / "results/aa_study_sets/sets.json").read_text())
    assert "unseen self-play partners vs FCP" in sets and "the human proxy vs PPO_BC" in sets


@pytest.mark.slow
def test_trainer_chain(workdir, monkeypatch, human_cache):
    ran = run_chain("trainer.md", workdir, monkeypatch, human_cache)
    assert ran[0] == "train/fcp.py"
    assert len(list((workdir / "runs/fcp_cramped_room/stage1/population").glob("*.ckpt"))) == 2 * 4
    assert (workdir / "runs/eval_fcp_heldout/crossplay.json").exists()


@pytest.mark.slow
def test_styles_study_chain(workdir, monkeypatch, human_cache):
    run_chain("styles_study.md", workdir, monkeypatch, human_cache)
    assert (workdir / "results/styles/clusters.json").exists()
    assert list((workdir / "results/styles_study/cramped_room").glob("*"))


def test_the_chains_parse():
    """Cheap: every documented command names a script that exists, and its flags parse."""
    for page in ("trainer.md", "aa_study.md", "styles_study.md"):
        for line in chain(page):
            for argv in expand(line):
                assert (REPO / argv[0]).exists(), f"docs/{page}: no script {argv[0]}"
    assert expand("for P in a b; do for S in x y; do python t.py --p $P --s $S; done; done") == [
        ["t.py", "--p", "a", "--s", "x"]]
