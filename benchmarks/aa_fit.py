"""Archetypal analysis for K = 1..8 together: jaxcook's time and residual against the public implementations.

The data: the study's play table (``cluster/playdata.py``; features objects_placed, onions_boiled,
soups_plated, soups_delivered), or ``--synthetic`` counts of the same shape (planted archetypes plus noise).
Every implementation gets the same raw rows and the residual is ``RSS = sum ||x - x_hat||^2`` in data units of
each implementation's own reconstruction, so the ratios compare like with like (AA commutes with translation
and uniform scaling; jaxcook's default scaling is of that kind).

* jaxcook: ``explained_variance_curve(x, ks)`` (defaults: 4 screened starts per K, warm start from K - 1). The
  first call includes compilation; the run time is the median of ``--reps`` further calls (the fits return
  host numpy arrays, so each call has finished when it returns).
* ``py_pcha==0.1.3`` (PCHA, FurthestSum start, 500 iterations, tol 1e-6; needs numpy < 2, so it runs in its own
  virtual environment via ``--pcha-python``), ``archetypes==0.12.2`` (``AA``, default ``pgd`` and
  ``init="furthest_sum"``; ``--archetypes-python``) and ``archetypax==0.1.2`` (``--archetypax-python``, off by
  default: Adam on a penalised objective, minutes per fit): each in a subprocess (its progress on stderr),
  ``--peer-restarts`` seeds per K (``--archetypes-restarts`` for archetypes alone, ~40 s per fit here), best
  RSS kept; their time is the sum over the restarts. Peers that are missing are reported so.

Machine, load average, versions recorded.

    python benchmarks/aa_fit.py --data results/playdata/cramped_room --pcha-python /tmp/pcha_venv/bin/python \
        --archetypes-python /tmp/aax_venv/bin/python --archetypes-restarts 2    # the table of docs/benchmarks.md
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PEERS = ("py_pcha", "archetypes", "archetypax")


# ------------------------------------------------------------------ peers (run in their own interpreters)

def _peer_fit(name: str, x: np.ndarray, k: int, seed: int) -> np.ndarray:
    """The peer's reconstruction of ``x`` [n, d] with K archetypes."""
    if name == "py_pcha":
        from py_pcha import PCHA

        np.random.seed(seed)  # its FurthestSum start draws the first point from numpy's global generator
        xc, s, _, _, _ = PCHA(x.T, k)
        return (np.asarray(xc) @ np.asarray(s)).T
    if name == "archetypes":
        import archetypes

        aa = archetypes.AA(n_archetypes=k, init="furthest_sum", random_state=seed)
        a = aa.fit_transform(x)
        return a @ aa.archetypes_
    if name == "archetypax":
        from archetypax import ArchetypalAnalysis

        aa = ArchetypalAnalysis(n_archetypes=k, random_seed=seed).fit(x)
        return np.asarray(aa.reconstruct())  # the weights it trained with (transform re-fits them)
    raise ValueError(name)


def _peer_main(name: str, data: str, out: str, ks: list[int], restarts: int) -> None:
    import importlib.metadata as md
    import warnings

    warnings.filterwarnings("ignore")
    x = np.load(data)
    res = {"version": md.version(name.replace("_", "-") if name == "py_pcha" else name), "fits": {}}
    for k in ks:
        rss, secs = [], []
        for seed in range(restarts):
            t0 = time.perf_counter()
            xh = _peer_fit(name, x, k, seed)
            secs.append(time.perf_counter() - t0)
            rss.append(float(np.sum((x - xh) ** 2)))
        res["fits"][str(k)] = {"rss": rss, "seconds": secs}
        print(f"{name} K={k} best RSS {min(rss):.2f} in {sum(secs):.1f}s", file=sys.stderr, flush=True)
    Path(out).write_text(json.dumps(res))


def run_peer(name: str, python: str, x: np.ndarray, ks: list[int], restarts: int, timeout: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        data, out = Path(tmp) / "x.npy", Path(tmp) / "out.json"
        np.save(data, x)
        cmd = [python, __file__, "--peer", name, "--peer-data", str(data), "--peer-out", str(out),
               "--ks", *map(str, ks), "--peer-restarts", str(restarts)]
        try:
            proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, timeout=timeout,  # progress on stderr
                                  env={**os.environ, "JAX_PLATFORMS": "cpu"})
        except subprocess.TimeoutExpired:
            return {"error": f"timed out after {timeout:.0f}s"}
        if proc.returncode or not out.exists():
            return {"error": f"exit status {proc.returncode} (its traceback is above)"}
        return json.loads(out.read_text())


# ------------------------------------------------------------------------------------------------- main

def synthetic_counts(n: int = 2600, seed: int = 0) -> np.ndarray:
    """[n, 4] non-negative integers: mixtures of 4 planted count profiles, Poisson noise, 3% outliers."""
    rng = np.random.default_rng(seed)
    planted = np.array([[28.0, 4.0, 1.0, 1.0], [2.0, 30.0, 2.0, 1.0], [3.0, 6.0, 11.0, 10.0], [15.0, 18.0, 6.0, 5.0]])
    w = rng.dirichlet(np.full(4, 0.4), n)
    x = rng.poisson(w @ planted).astype(float)
    out = rng.random(n) < 0.03
    x[out] = rng.poisson(rng.uniform(0, 35, (out.sum(), 4)))
    return x


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default="results/playdata/cramped_room", help="play-data path without suffix")
    p.add_argument("--synthetic", action="store_true", help="planted synthetic counts instead of --data")
    p.add_argument("--ks", type=int, nargs="+", default=list(range(1, 9)))
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--pcha-python", default=None, help="interpreter with py_pcha==0.1.3 (numpy < 2)")
    p.add_argument("--archetypes-python", default=None, help="interpreter with archetypes==0.12.2")
    p.add_argument("--archetypax-python", default=None, help="interpreter with archetypax==0.1.2")
    p.add_argument("--peer-restarts", type=int, default=4, help="seeds per K for each peer (default: %(default)s)")
    p.add_argument("--archetypes-restarts", type=int, default=None,
                   help="seeds per K for archetypes only (its pgd takes ~40 s per fit here; default: --peer-restarts)")
    p.add_argument("--peer-timeout", type=float, default=3600.0, help="seconds per peer (all K)")
    p.add_argument("--json", default=None, help="also write the results here")
    p.add_argument("--peer", choices=PEERS, help=argparse.SUPPRESS)
    p.add_argument("--peer-data", help=argparse.SUPPRESS)
    p.add_argument("--peer-out", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.peer:
        return _peer_main(a.peer, a.peer_data, a.peer_out, a.ks, a.peer_restarts)

    import jax

    from jaxcook.solvers.archetypal import explained_variance_curve

    if a.synthetic:
        x, source = synthetic_counts(), "synthetic"
    else:
        from jaxcook.archetypes.playdata import STUDY_FEATURES
        from jaxcook.io.tables import load_table

        table, _ = load_table(a.data)
        x, source = np.stack([table[f] for f in STUDY_FEATURES], 1).astype(np.float64), a.data
    ks = sorted(a.ks)
    t0 = time.perf_counter()
    fits = explained_variance_curve(x, ks)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(a.reps):
        t0 = time.perf_counter()
        fits = explained_variance_curve(x, ks)
        times.append(time.perf_counter() - t0)
    ours = {k: f.rss for k, f in fits.items()}
    tss = float(np.sum((x - x.mean(0)) ** 2))

    peers = {}
    for name, py in (("py_pcha", a.pcha_python), ("archetypes", a.archetypes_python),
                     ("archetypax", a.archetypax_python)):
        r = a.archetypes_restarts if name == "archetypes" and a.archetypes_restarts else a.peer_restarts
        peers[name] = run_peer(name, py, x, ks, r, a.peer_timeout) if py else {"error": "not run"}

    print(f"{source}: {x.shape[0]} rows x {x.shape[1]} features, K = {ks[0]}..{ks[-1]}")
    print(f"jaxcook: first call (compile + run) {compile_s:.1f} s; run median {np.median(times):.3f} s "
          f"(min {np.min(times):.3f}, {a.reps} reps)")
    for name, res in peers.items():
        if "error" in res:
            print(f"{name}: {res['error']}")
    live = [n for n, r in peers.items() if "error" not in r]
    head = f"{'K':>2} {'jaxcook RSS':>12} {'EV':>7}"
    for n in live:
        head += f" | {n + ' best':>16} {'ours/best':>9} {'s/K':>7}"
    print(head)
    for k in ks:
        line = f"{k:>2} {ours[k]:12.2f} {fits[k].explained_variance:7.4f}"
        for n in live:
            fk = peers[n]["fits"].get(str(k))
            if fk:
                best = min(fk["rss"])
                line += f" | {best:16.2f} {ours[k] / best:9.4f} {sum(fk['seconds']):7.1f}"
        print(line)
    record = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
              "loadavg": os.getloadavg(), "jax": jax.__version__, "numpy": np.__version__, "source": source,
              "rows": int(x.shape[0]), "tss": tss, "compile_s": compile_s, "run_s": times,
              "jaxcook_rss": ours, "iterations": {k: f.iterations for k, f in fits.items()},
              "peers": {n: ({"version": r["version"], "fits": r["fits"]} if "error" not in r else r)
                        for n, r in peers.items()}}
    print(json.dumps({k: record[k] for k in ("machine", "cpus", "loadavg", "jax", "numpy", "compile_s")}
                     | {"run_median_s": float(np.median(times)),
                        "peer_versions": {n: r.get("version") for n, r in peers.items()}}))
    if a.json:
        Path(a.json).write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    if "--peer" in sys.argv:  # a peer's child runs in the peer's interpreter, where jaxcook is not installed
        main()
    else:
        from jaxcook.io.cli import run_script

        run_script(main, compile_cache=False)  # it times compiles
