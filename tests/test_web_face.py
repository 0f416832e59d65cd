"""The web package's public face: ``jaxcook.study`` builds on ``jaxcook.web`` through the names it exports and
the :class:`~jaxcook.web.Extension` protocol only; handlers are module-level functions; functions stay short."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import jaxcook.web as web
from jaxcook.study import app as study_app
from jaxcook.study.flow import StudyFlow
from jaxcook.web import app as web_app

ROOT = Path(__file__).resolve().parents[1] / "jaxcook"
MAX_LINES = 80
# study/analysis.py's statistics move to solvers/ (issue 25, item 4); its long sampler goes with them
NOT_YET = {("study/analysis.py", "_signed_rank_batch")}


def _imports_of_web(path: Path):
    """(line, module, name) of every name a file imports from ``jaxcook.web`` or below it."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jaxcook.web"):
            for alias in node.names:
                yield node.lineno, node.module, alias.name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("jaxcook.web"):
                    yield node.lineno, alias.name, "*"


def test_the_study_imports_only_names_that_jaxcook_web_exports():
    seen, bad = 0, []
    for path in sorted((ROOT / "study").glob("*.py")):
        for line, module, name in _imports_of_web(path):
            seen += 1
            if module != "jaxcook.web" or name not in web.__all__:
                bad.append(f"{path.name}:{line}: from {module} import {name}")
    assert seen >= 10  # the study does build on the server (the check is not vacuous)
    assert not bad, "jaxcook.study imports web names outside jaxcook.web.__all__:\n" + "\n".join(bad)
    for name in web.__all__:  # and every exported name exists
        assert hasattr(web, name), name


def test_the_study_is_an_extension_with_its_own_routes_and_tables():
    assert issubclass(StudyFlow, web.Extension)
    for hook in ("routes", "create_tables", "on_start", "on_stop", "on_game_end"):
        assert getattr(StudyFlow, hook) is not getattr(web.Extension, hook), hook  # overridden, not the no-op
    assert {r.path for r in study_app.ROUTES} >= {"/study", "/api/study/consent", "/api/study/admin/progress"}


def test_request_handlers_are_module_level_functions():
    routes = list(web_app.ROUTES) + list(web_app.PAGE_ROUTES) + list(study_app.ROUTES)
    handlers = [r.endpoint for r in routes if hasattr(r, "endpoint") and inspect.isfunction(r.endpoint)]
    assert len(handlers) >= 20
    for fn in handlers:
        assert "<locals>" not in fn.__qualname__, f"{fn.__module__}.{fn.__qualname__} is nested"
        assert getattr(inspect.getmodule(fn), fn.__name__) is fn


def test_no_function_of_rl_web_or_study_is_over_80_lines_without_a_reason():
    long = []
    for pkg in ("rl", "web", "study"):
        for path in sorted((ROOT / pkg).glob("*.py")):
            rel = f"{pkg}/{path.name}"
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    doc = ast.get_docstring(node) or ""
                    if lines > MAX_LINES and "Long:" not in doc and (rel, node.name) not in NOT_YET:
                        long.append(f"{rel}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, "functions over 80 lines with no 'Long: <reason>' in their docstring:\n" + "\n".join(long)
