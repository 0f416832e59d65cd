"""Time of the player-style study's exhaustive clustering search (``clustering.exhaustive_search``).

Synthetic players: ``--players`` rows of ``--features`` style features in [0, 1] (three planted style groups
plus noise, min-max normalised per column, as the study's features are). The search runs PCA -> k-means
(``--restarts`` restarts, at most ``--iters`` Lloyd iterations) -> Davies-Bouldin for every subset of sizes
``--sizes``, PCA dimensions 2 and 3 and k in ``--ks``. The first call includes compilation (one compile);
the reported run time is the median of ``--reps`` further calls (the search returns host numpy arrays, so
every call has finished when it returns). Machine and versions recorded.

    python benchmarks/style_search.py --features 14 --players 152
"""

import argparse
import json
import os
import platform
import time

import jax
import numpy as np

from jaxcook.io.cli import run_script
from jaxcook.solvers.clustering import exhaustive_search, search_configs


def synthetic_features(players: int, features: int, seed: int = 0) -> np.ndarray:
    """[players, features] in [0, 1]: three planted groups along random directions, plus noise."""
    rng = np.random.default_rng(seed)
    groups = rng.integers(0, 3, players)
    means = rng.uniform(0.0, 1.0, (3, features))
    x = means[groups] + rng.normal(0.0, 0.25, (players, features))
    lo, hi = x.min(axis=0), x.max(axis=0)
    return (x - lo) / np.where(hi > lo, hi - lo, 1.0)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--features", type=int, default=14)
    p.add_argument("--players", type=int, default=152)
    p.add_argument("--sizes", type=int, nargs=2, default=(3, 10), metavar=("MIN", "MAX"))
    p.add_argument("--ks", type=int, nargs=2, default=(3, 7), metavar=("MIN", "MAX"))
    p.add_argument("--restarts", type=int, default=10)
    p.add_argument("--iters", type=int, default=100)
    p.add_argument("--chunk", type=int, default=256)
    p.add_argument("--slots", type=int, default=128)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--reps", type=int, default=3)
    a = p.parse_args(argv)
    x = synthetic_features(a.players, a.features)
    names = [f"feature_{i}" for i in range(a.features)]
    sizes = range(a.sizes[0], min(a.sizes[1], a.features) + 1)
    ks = range(a.ks[0], a.ks[1] + 1)
    configs = len(search_configs(a.features, sizes, (2, 3), ks)[1])

    def search():
        return exhaustive_search(x, names, sizes=sizes, pca_dims=(2, 3), ks=ks, restarts=a.restarts,
                                 iters=a.iters, key=jax.random.PRNGKey(0), chunk=a.chunk, slots=a.slots,
                                 threads=a.threads)

    t0 = time.perf_counter()
    first = search()
    first_s = time.perf_counter() - t0
    times = []
    for _ in range(a.reps):
        t0 = time.perf_counter()
        res = search()
        times.append(time.perf_counter() - t0)
    assert np.array_equal(res.labels, first.labels) and np.array_equal(res.db, first.db)  # deterministic
    run_s = float(np.median(times))
    best = res.table(1)[0]
    print(f"{a.players} players x {a.features} features, sizes {sizes.start}..{sizes.stop - 1}, PCA (2, 3), "
          f"k {ks.start}..{ks.stop - 1}, {a.restarts} restarts: {configs} clusterings")
    print(f"  first call {first_s:.1f} s (compile + run), run {run_s:.2f} s (median of {a.reps}): "
          f"{configs / run_s:.0f} configs/s, compile ~{first_s - run_s:.1f} s")
    print(f"  best: {best['features']} n_pca={best['n_pca']} k={best['k']} DB={best['db']:.4f}; "
          f"{int(np.isinf(res.db).sum())} configurations with an empty cluster")
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    print(json.dumps({"machine": platform.processor() or platform.machine(), "cores": cores,
                      "backend": jax.default_backend(), "jax": jax.__version__, "numpy": np.__version__,
                      "players": a.players, "features": a.features, "configs": configs,
                      "restarts": a.restarts, "chunk": a.chunk, "slots": a.slots, "threads": a.threads,
                      "first_call_s": first_s, "run_s": run_s, "configs_per_s": configs / run_s}))


if __name__ == "__main__":
    run_script(main, compile_cache=False)  # it times compiles
