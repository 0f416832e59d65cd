"""Re-running a study as its page documents it and comparing the fresh numbers with the recorded ones.

A study's page (``docs/<page>.md``) lists its commands under ``## Commands`` and cites a results JSON (kept in
``benchmarks/results/``) written by the same evaluation script; :func:`page_commands` reads the commands,
:func:`numbers` takes the comparable numbers out of a results file (each a mean with its standard error), and
:func:`compare` flags each number that moved beyond the noise band: ``|fresh - recorded| > max(3 * sqrt(se_rec^2 +
se_fresh^2), 5% of |recorded|, 2 points)`` (two runs of the same code on the same seeds agree exactly; the band is
for other machines and library versions). :func:`config_changes` names the run configs that differ, the usual
reason a number drifts. ``benchmarks/study_check.py`` is the command.
"""

from __future__ import annotations

import math
import re
import shlex
from collections.abc import Mapping
from pathlib import Path

SIGMAS = 3.0
REL = 0.05
FLOOR = 2.0


def page_commands(page: str | Path, blocks: int = 1) -> list[str]:
    """The command lines of the first ``blocks`` indented code blocks under the page's ``## Commands`` heading
    (up to the next ``## `` heading), comments kept."""
    text = Path(page).read_text()
    if "\n## Commands" not in text:
        raise ValueError(f"{page} has no '## Commands' section")
    section = text.split("\n## Commands", 1)[1].split("\n## ", 1)[0]
    out, found, inside = [], 0, False
    for line in section.splitlines()[1:]:
        if line.startswith("    ") and line.strip():
            if not inside:
                found += 1
                inside = True
                if found > blocks:
                    break
            out.append(line.strip())
        elif line.strip():
            inside = False
    if not out:
        raise ValueError(f"{page}: no command block under '## Commands'")
    return out


_FOR = re.compile(r"for (\w+) in ([^;]+); do (.*); done(\s+#.*)?")


def expand(line: str) -> list[list[str]]:
    """Every argv of one command line: ``for V in a b; do BODY; done`` (nested loops too) runs BODY once per
    value, in order; a trailing ``# comment`` is dropped."""
    code = line.strip()
    m = _FOR.fullmatch(code)
    if m:
        var, values, body = m.group(1), m.group(2).split(), m.group(3)
        return [argv for v in values for argv in expand(body.replace(f"${var}", v))]
    argv = shlex.split(code, comments=True)
    if not argv or argv[0] != "python":
        raise ValueError(f"not a python command: {line!r}")
    return [argv]


def numbers(kind: str, results: Mapping) -> dict[str, tuple[float, float]]:
    """``{name: (mean, se)}`` of a results JSON: ``styles`` (eval/styles_study.py: each run's training return and
    score with each partner), ``human_proxy`` (eval/human_proxy.py: each layout's pairings), ``bc_seeds``
    (eval/bc_seeds.py: each layout's BC rows, mean over BC seeds), ``aa_sets`` (eval/aa_study_sets.py: per
    comparison, pooled over the sets, each AA agent's score and its difference from the baseline, and the
    baseline's score; the standard error from the 95% interval, half its width / 1.96)."""
    out = {}
    if kind == "styles":
        for run, row in results["results"].items():
            for key, v in row.items():
                if isinstance(v, (list, tuple)) and len(v) == 2 and key not in ("per_seed",):
                    out[f"{run} | {key}"] = (float(v[0]), float(v[1]))
    elif kind == "human_proxy":
        for lay, r in results["results"].items():
            for row, (m, se) in r["results"].items():
                out[f"{lay} | {row}"] = (float(m), float(se))
    elif kind == "bc_seeds":
        for lay, r in results.items():
            if lay == "provenance":
                continue
            for row, (m, se, *_) in r["summary"].items():
                out[f"{lay} | {row}"] = (float(m), float(se))
    elif kind == "aa_sets":
        se = lambda c: (float(c["hi"]) - float(c["lo"])) / (2 * 1.96)
        for comp, v in results.items():
            if comp == "provenance":
                continue
            pooled, base = v["pooled"], v["baseline"]
            for agent, cell in pooled.items():
                if agent.startswith("AA ("):
                    out[f"{comp} | {agent}"] = (float(cell["score"]["mean"]), se(cell["score"]))
                    out[f"{comp} | {agent} - {base}"] = (float(cell["vs_baseline"]["mean"]), se(cell["vs_baseline"]))
            out[f"{comp} | {base}"] = (float(pooled[base]["score"]["mean"]), se(pooled[base]["score"]))
    else:
        raise ValueError(f"unknown results kind {kind!r}; use styles, human_proxy, bc_seeds or aa_sets")
    return out


def band(recorded: tuple[float, float], fresh: tuple[float, float]) -> float:
    """The largest difference read as noise (module docstring)."""
    return max(SIGMAS * math.hypot(recorded[1], fresh[1]), REL * abs(recorded[0]), FLOOR)


def compare(recorded: Mapping[str, tuple[float, float]], fresh: Mapping[str, tuple[float, float]]) -> list[dict]:
    """One row per recorded number: ``{"name", "recorded", "fresh", "band", "ok"}``; a number the fresh run lacks
    is not ok (``fresh`` None); numbers only the fresh run has are listed as ok with ``recorded`` None."""
    rows = []
    for name, rec in recorded.items():
        new = fresh.get(name)
        if new is None:
            rows.append({"name": name, "recorded": rec, "fresh": None, "band": None, "ok": False})
            continue
        b = band(rec, new)
        rows.append({"name": name, "recorded": rec, "fresh": new, "band": b, "ok": abs(new[0] - rec[0]) <= b})
    rows += [{"name": n, "recorded": None, "fresh": v, "band": None, "ok": True}
             for n, v in fresh.items() if n not in recorded]
    return rows


def format_rows(rows: list[dict]) -> str:
    width = max([len(r["name"]) for r in rows] + [6])
    fmt = lambda v: "-" if v is None else f"{v[0]:8.1f} ± {v[1]:5.1f}"
    lines = [f"{'number':{width}s} | {'recorded':>16s} | {'fresh':>16s} | {'diff':>7s} | {'band':>5s} |"]
    for r in rows:
        diff = "-" if r["fresh"] is None or r["recorded"] is None else f"{r['fresh'][0] - r['recorded'][0]:+7.1f}"
        b = "-" if r["band"] is None else f"{r['band']:5.1f}"
        lines.append(f"{r['name']:{width}s} | {fmt(r['recorded']):>16s} | {fmt(r['fresh']):>16s} | {diff:>7s} | "
                     f"{b:>5s} | {'ok' if r['ok'] else 'DRIFT' if r['fresh'] is not None else 'MISSING'}")
    return "\n".join(lines)


def config_changes(recorded: Mapping, fresh: Mapping) -> list[str]:
    """``"run: key recorded -> fresh"`` for every config field that differs between the runs two results files
    name (their ``provenance.runs``), matched by name."""
    a = (recorded.get("provenance") or {}).get("runs") or {}
    b = (fresh.get("provenance") or {}).get("runs") or {}
    out = []
    for name in sorted(set(a) & set(b)):
        ca, cb = (a[name] or {}).get("config", {}), (b[name] or {}).get("config", {})
        out += [f"{name}: {k} {ca.get(k)!r} -> {cb.get(k)!r}" for k in sorted(set(ca) | set(cb))
                if ca.get(k) != cb.get(k)]
    return out
