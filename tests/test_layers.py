"""The package's floors: every module of ``jaxcook/`` imports only from its own layer or the ones below it, and
never from inside a function (a deferred import is how a cycle hides).

A new upward import fails here with the module, the line and the rule it breaks. Changing ``ALLOWED`` is a
design decision: say why in the commit.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "jaxcook"

# each package and the jaxcook packages it may import (besides itself), bottom to top
ALLOWED: dict[str, set[str]] = {
    "env": set(),  # the simulator
    "io": set(),  # checkpoints, tables, configs: files only
    "solvers": set(),  # pure numerical algorithms with no game knowledge
    "agents": {"env", "io"},  # the policy interface, networks, game loops, loading policies
    "human": {"env", "io", "agents"},  # the 2019 data, behaviour cloning
    "compat": {"env", "io", "agents"},  # faces for other projects' APIs (JaxMARL, PettingZoo, Gymnasium, overcooked_ai)
    "rl": {"env", "io", "agents", "human"},  # PPO, runs, FCP, PPO_BC (with BC partners)
    "archetypes": {"env", "io", "agents", "human", "rl", "solvers"},  # the AA study
    "styles": {"env", "io", "agents", "human", "rl", "solvers"},  # the player-style study
    "evaluation": {"env", "io", "agents", "human", "rl", "solvers", "archetypes", "styles"},
    # the pretrained agents shipped in the package: loading them, their cards (scores from agents.play)
    "zoo": {"env", "io", "agents", "human"},
    # agent sources: the one grammar of "which agent" (the server's partners, the study file's agents) and its loader
    "sources": {"env", "io", "agents", "human", "rl", "solvers", "archetypes", "zoo"},
    "web": {"env", "io", "agents", "human", "rl", "solvers", "archetypes", "styles", "evaluation", "zoo", "sources"},
    "study": {"env", "io", "agents", "human", "rl", "solvers", "archetypes", "styles", "evaluation", "web", "zoo",
              "sources"},
}
TOP = {"__init__": {"env"}}  # jaxcook/__init__.py re-exports the simulator only


def _layer(path: Path, root: Path) -> str:
    rel = path.relative_to(root)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(tree: ast.AST, module: str):
    """(line, imported jaxcook package or None, inside a function?) for every import statement."""
    parents = {}
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            parents[child] = node

    def in_function(node):
        while node in parents:
            node = parents[node]
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                return True
        return False

    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the module's package
                base = module.split(".")[: -node.level]
                names = [".".join(base + ([node.module] if node.module else []))]
            elif node.module:
                names = [node.module]
            if node.module == "jaxcook" or (node.level and not node.module):
                names = [f"{names[0]}.{a.name}" for a in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "jaxcook":
                yield node.lineno, (parts[1] if len(parts) > 1 else "__init__"), in_function(node)


def _violations(root: Path = ROOT) -> list[str]:
    out = []
    for path in sorted(root.rglob("*.py")):
        layer = _layer(path, root)
        module = ".".join(("jaxcook", *path.relative_to(root).with_suffix("").parts))
        allowed = ALLOWED.get(layer, TOP.get(layer))
        if allowed is None:
            out.append(f"{path}: package {layer!r} has no place in ALLOWED (add it, with what it may import)")
            continue
        for line, target, deferred in _imports(ast.parse(path.read_text(), str(path)), module):
            where = f"{path.relative_to(root.parent)}:{line}"
            if target != layer and target not in allowed:
                out.append(f"{where}: {layer} imports jaxcook.{target} (allowed: {sorted(allowed) or 'none'})")
            if deferred:
                out.append(f"{where}: a jaxcook import inside a function (import at the top; a cycle means a "
                           f"layer is wrong)")
    return out


def test_every_import_goes_down():
    assert _violations() == []


def test_every_package_has_a_layer():
    packages = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert packages <= set(ALLOWED), packages - set(ALLOWED)


@pytest.mark.parametrize("source,expect", [
    ("from jaxcook.rl.ppo import make_train\n", "agents imports jaxcook.rl"),
    ("import jaxcook.evaluation.crossplay\n", "agents imports jaxcook.evaluation"),
    ("from jaxcook import styles\n", "agents imports jaxcook.styles"),
    ("def f():\n    from jaxcook.env import make_params\n", "inside a function"),
    ("from ..human import bc\n", "agents imports jaxcook.human"),
    ("from jaxcook.env import make_params\nfrom . import policy\nimport numpy\n", None),
])
def test_the_check_catches_an_upward_import(tmp_path, source, expect):
    """The walker itself: a module planted in ``agents`` with an upward or deferred import is reported."""
    fake = tmp_path / "jaxcook"
    (fake / "agents").mkdir(parents=True)
    (fake / "agents" / "__init__.py").write_text("")
    (fake / "agents" / "planted.py").write_text(source)
    found = _violations(fake)
    if expect is None:
        assert found == []
    else:
        assert len(found) == 1 and expect in found[0], found


def test_the_suites_longest_first_order_names_files_that_exist():
    """conftest hands the longest test files out first (CI's wall time depends on it): a renamed or removed file
    must be renamed there too, or it silently loses its place."""
    from conftest import LONGEST_FIRST

    here = Path(__file__).resolve().parent
    missing = [name for name in LONGEST_FIRST if not (here / name).is_file()]
    assert not missing, f"conftest.LONGEST_FIRST names files that are not in tests/: {missing}"
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
