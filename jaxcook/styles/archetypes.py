"""Archetypal analysis (Cutler & Breiman 1994) by PCHA (Mørup & Hansen 2012), jitted, with restarts.

Model: ``X ≈ S^T (C^T X)`` for data ``X`` [n, d] (rows are points): the K archetypes ``Z = C^T X`` are convex
combinations of data points (``C`` [n, K], columns on the simplex) and every point is a convex combination of
archetypes (``S`` [K, n], columns on the simplex). PCHA alternates projected-gradient blocks on ``C`` and ``S``
with a step that grows x1.2 on success and halves on failure; the residual is computed from K x K and K x n
products only. Initialisation: FurthestSum (greedy farthest points, with the reference's 10 refinement swaps)
from a random first point, and a random ``S``; ``restarts`` of them run vmapped and the lowest residual wins.

Numerics: the fit runs in float64 (``jax.enable_x64`` locally; PCHA's acceptance test ``SSE <= SSE_old (1 +
1e-9)`` cannot fire in float32). The data are centred and divided by their overall RMS first: AA commutes with
translation and uniform scaling, so this changes nothing but the conditioning, and the fit is the same whatever
the data's magnitude. Per-feature z-scoring (``scale="standard"``) *does* change which archetypes are found; it is
an option, not the default. Explained variance is centred: ``1 - RSS / ||X - mean||^2`` (PCHA's own figure
divides by the uncentred ``||X||^2``).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxcook.styles.simplex import simplex_lstsq


class AAError(ValueError):
    """Input archetypal analysis cannot use (the message names the problem)."""


def _project_cols(m: jax.Array) -> jax.Array:
    """PCHA's map onto the simplex (clip at 0, renormalise each column); an all-zero column becomes uniform."""
    m = jnp.clip(m, 0.0, None)
    total = m.sum(axis=0, keepdims=True)
    return jnp.where(total > 0, m / jnp.where(total > 0, total, 1.0), 1.0 / m.shape[0])


def _sse(sst, xctx, ctxtxc, s):
    """||X - X C S||^2 (points as columns) from XC^T X [K, n], (XC)^T XC [K, K] and S."""
    return sst - 2.0 * jnp.sum(xctx * s) + jnp.sum(ctxtxc * (s @ s.T))


def furthest_sum(x: jax.Array, k: int, first: jax.Array, refine: int = 10) -> jax.Array:
    """int32 [k]: FurthestSum indices of ``k`` points of ``x`` [n, d] starting from index ``first``."""
    n = x.shape[0]
    sq = jnp.sum(x * x, axis=1)

    def dist_to(i):
        return jnp.sqrt(jnp.clip(sq - 2.0 * x @ x[i] + sq[i], 0.0, None))

    first = jnp.asarray(first, jnp.int32)
    idx = jnp.zeros((k,), jnp.int32).at[0].set(first)
    chosen = jnp.zeros((n,), bool).at[first].set(True)
    total = dist_to(first)

    def add(j, carry):
        idx, chosen, total = carry
        new = jnp.argmax(jnp.where(chosen, -jnp.inf, total)).astype(jnp.int32)
        return idx.at[j].set(new), chosen.at[new].set(True), total + dist_to(new)

    idx, chosen, total = jax.lax.fori_loop(1, k, add, (idx, chosen, total))

    def swap(r, carry):  # drop the oldest point, pick the farthest from the rest again
        idx, chosen, total = carry
        old = idx[0]
        total = total - dist_to(old)
        chosen = chosen.at[old].set(False)
        new = jnp.argmax(jnp.where(chosen, -jnp.inf, total)).astype(jnp.int32)
        return jnp.concatenate([idx[1:], new[None]]), chosen.at[new].set(True), total + dist_to(new)

    if k > 1:
        idx, chosen, total = jax.lax.fori_loop(0, refine, swap, (idx, chosen, total))
    return idx


@functools.partial(jax.jit, static_argnames=("k", "max_iter", "inner"))
def pcha(xt: jax.Array, k: int, key: jax.Array, max_iter: int = 500, tol: float = 1e-6, inner: int = 10,
         c_init: jax.Array | None = None, s_init: jax.Array | None = None, w: jax.Array | None = None,
         xt_c: jax.Array | None = None):
    """One PCHA fit. ``xt`` [d, n]: the points as columns, ``w`` [n] their multiplicities (default 1);
    ``xt_c`` [d, m]: the points archetypes are built from (default ``xt``; the convex-hull vertices suffice).
    Returns ``(C [m, K], S [K, n], sse, iterations)`` with ``sse = sum_i w_i ||x_i - X_c C s_i||^2``.
    ``c_init`` [m, K] / ``s_init`` [K, n] replace the FurthestSum / random start (a warm start from fewer
    archetypes: the SSE starts at that fit's and PCHA never raises it)."""
    d, n = xt.shape
    dtype = xt.dtype
    w = jnp.ones((n,), dtype) if w is None else w.astype(dtype)
    xt_c = xt if xt_c is None else xt_c
    m_c = xt_c.shape[1]
    sst = jnp.sum(w * jnp.sum(xt * xt, axis=0))
    n_eff = jnp.sum(w)
    k_first, k_s = jax.random.split(key)
    first = jax.random.randint(k_first, (), 0, m_c)
    if c_init is None:
        c = jax.nn.one_hot(furthest_sum(xt_c.T, k, first), m_c, dtype=dtype).T  # [m, K]
    else:
        c = c_init.astype(dtype)
    s = -jnp.log(jax.random.uniform(k_s, (k, n), dtype, minval=1e-12, maxval=1.0 - 1e-6))
    s = s / s.sum(axis=0, keepdims=True)
    if s_init is not None:
        s = s_init.astype(dtype)
    accept = 1.0 + 1e-9

    def line_search(step, sse_old, candidate, current):
        """PCHA's step rule with one try per inner step: accept and grow the step x1.2 if the SSE did not
        rise, else keep the current point and halve the step (the retry is the next inner step). No nested
        loop, so restarts vmap without masking."""
        val, sse = candidate(step)
        ok = (sse <= sse_old * accept) & jnp.isfinite(sse)
        val = jax.tree.map(lambda a, b: jnp.where(ok, a, b), val, current)
        return val, jnp.where(ok, sse, sse_old), jnp.where(ok, step * 1.2, step / 2.0)

    def sse_s(ztx, ztz, s):
        return sst - 2.0 * jnp.sum(ztx * s * w) + jnp.sum(ztz * ((s * w) @ s.T))

    def s_block(s, mu, sse, ztx, ztz):
        def one(_, st):
            s, mu, sse = st
            g = (ztz @ s - ztx) / (sst / n_eff)  # each column is its own problem: unweighted direction
            g = g - jnp.sum(g * s, axis=0, keepdims=True)

            def cand(m):
                s_new = _project_cols(s - m * g)
                return s_new, sse_s(ztx, ztz, s_new)

            s, sse, mu = line_search(mu, sse, cand, s)
            return s, mu, sse

        return jax.lax.fori_loop(0, inner, one, (s, mu, sse))

    def c_block(c, mu, sse, s):
        xst = xt @ (s * w).T  # [d, K]
        sst_k = (s * w) @ s.T  # [K, K]
        xctxst = xt_c.T @ xst  # [m, K]

        def one(_, st):
            c, mu, sse = st
            z = xt_c @ c
            g = (xt_c.T @ (z @ sst_k) - xctxst) / sst
            g = g - jnp.sum(g * c, axis=0, keepdims=True)

            def cand(m):
                c_new = _project_cols(c - m * g)
                z_new = xt_c @ c_new
                return c_new, sst - 2.0 * jnp.sum(z_new * xst) + jnp.sum((z_new.T @ z_new) * sst_k)

            c, sse, mu = line_search(mu, sse, cand, c)
            return c, mu, sse

        return jax.lax.fori_loop(0, inner, one, (c, mu, sse))

    z = xt_c @ c
    ztx, ztz = z.T @ xt, z.T @ z
    sse0 = sse_s(ztx, ztz, s)
    s, mu_s, sse = jax.lax.fori_loop(0, 25 // inner + 1, lambda i, st: s_block(*st, ztx, ztz),
                                     (s, jnp.asarray(1.0, dtype), sse0))

    def cond(st):
        _, _, mu_c, mu_s, sse, sse_old, it = st
        # an iteration whose every step was rejected (steps still shrinking) is not convergence
        stalled = (sse == sse_old) & (jnp.maximum(mu_c, mu_s) > 1e-30)
        moving = (jnp.abs(sse_old - sse) >= tol * jnp.abs(sse)) | stalled
        return (it < max_iter) & moving & (sse > 1e-12 * sst)

    def body(st):
        c, s, mu_c, mu_s, sse, _, it = st
        sse_old = sse
        c, mu_c, sse = c_block(c, mu_c, sse, s)
        z = xt_c @ c
        s, mu_s, sse = s_block(s, mu_s, sse, z.T @ xt, z.T @ z)
        return c, s, mu_c, mu_s, sse, sse_old, it + 1

    st = (c, s, jnp.asarray(1.0, dtype), mu_s, sse, sse + 2 * jnp.abs(sse) + 1.0, 0)
    c, s, _, _, sse, _, it = jax.lax.while_loop(cond, body, st)
    return c, s, sse, it


@dataclasses.dataclass
class AAFit:
    """One fitted K: archetypes in data units, weights of the fitted points, residual and explained variance."""

    k: int
    archetypes: np.ndarray  # [K, d] in the data's units
    weights: np.ndarray  # [n, K] convex weights of each fitted point (rows sum to 1)
    coefs: np.ndarray  # [K, n] each archetype as a convex combination of the data points
    rss: float  # residual sum of squares, data units
    explained_variance: float  # centred: 1 - RSS / ||X - mean||^2
    iterations: int
    restart_rss: np.ndarray  # [R] residual of every restart (data units)
    hull_c: np.ndarray  # [m, K] the fit over the hull vertices (for warm starts)
    unique_s: np.ndarray  # [K, u] weights of the distinct points (for warm starts)


def _check_data(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise AAError(f"data must be a 2-d array [points, features], got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise AAError(f"data contain NaN or infinite values (first at row {bad[0]}, feature {bad[1]})")
    return x


def _prepare(x: np.ndarray, scale: str):
    mean = x.mean(axis=0)
    xc = x - mean
    if scale == "global":
        s = np.sqrt(np.mean(xc**2)) or 1.0
        unit = np.full(x.shape[1], s)
    elif scale == "standard":
        sd = xc.std(axis=0)
        unit = np.where(sd > 0, sd, 1.0)
    elif scale == "none":
        unit = np.ones(x.shape[1])
    else:
        raise AAError(f"unknown scale {scale!r}; use 'global' (default), 'standard' or 'none'")
    return xc / unit, mean, unit


def _hull_vertices(u: np.ndarray) -> np.ndarray:
    """Indices of the convex-hull vertices of ``u`` [n, d] (all points when qhull cannot help)."""
    n, d = u.shape
    if n <= d + 1 or d < 2 or d > 6:
        return np.arange(n)
    try:
        from scipy.spatial import ConvexHull

        return np.sort(ConvexHull(u).vertices)
    except Exception:  # flat (lower-dimensional) data, or scipy missing: use every point
        return np.arange(n)


def fit_archetypes(x, k: int, restarts: int = 8, max_iter: int = 500, tol: float = 1e-6, scale: str = "global",
                   seed: int = 0, warm_start: AAFit | None = None) -> AAFit:
    """Fit K archetypes to ``x`` [n, d]; keeps the best of ``restarts`` vmapped PCHA runs (plus, given a fit with
    fewer archetypes, one run started from its archetypes and the points farthest from them).

    The problem is reduced exactly before fitting: repeated rows become one weighted point, and archetypes are
    built from the convex hull's vertices only (every convex combination of the data is one of them)."""
    x = _check_data(x)
    n, d = x.shape
    if not 1 <= k <= n:
        raise AAError(f"K={k} archetypes need 1 <= K <= the number of points ({n})")
    z, mean, unit = _prepare(x, scale)
    uniq, first, inverse, counts = np.unique(z, axis=0, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    hull = _hull_vertices(uniq)
    if k > len(hull):  # more archetypes than hull vertices: let every distinct point be a candidate
        hull = np.arange(len(uniq))
    if k > len(hull):
        raise AAError(f"K={k} archetypes need at least K distinct points; the data have {len(uniq)}")
    with jax.enable_x64(True):
        ut = jnp.asarray(uniq.T, jnp.float64)
        ct = jnp.asarray(uniq[hull].T, jnp.float64)
        wts = jnp.asarray(counts, jnp.float64)
        fit = lambda kk, **kw: pcha(ut, k, kk, max_iter=max_iter, tol=tol, w=wts, xt_c=ct, **kw)  # noqa: E731
        keys = jax.random.split(jax.random.PRNGKey(seed), restarts)
        c, s, sse, it = jax.vmap(fit)(keys)
        c, s, sse, it = (np.asarray(v) for v in (c, s, sse, it))
        if warm_start is not None and 0 < warm_start.k < k and warm_start.hull_c.shape[0] == len(hull):
            z0 = warm_start.hull_c.T @ uniq[hull]  # previous archetypes, fitted space
            resid = np.sum((uniq[hull] - np.asarray(simplex_lstsq(jnp.asarray(uniq[hull]), jnp.asarray(z0))) @ z0) ** 2, 1)
            extra = np.argsort(-resid)[: k - warm_start.k]  # the worst-explained vertices start the new ones
            c0 = np.concatenate([warm_start.hull_c, np.eye(len(hull))[:, extra]], axis=1)
            s0 = np.concatenate([warm_start.unique_s, np.zeros((k - warm_start.k, len(uniq)))], axis=0)
            cw, sw, ssew, itw = fit(keys[0], c_init=jnp.asarray(c0), s_init=jnp.asarray(s0))
            c, s = np.concatenate([c, np.asarray(cw)[None]]), np.concatenate([s, np.asarray(sw)[None]])
            sse = np.concatenate([sse, np.asarray(ssew)[None]])
            it = np.concatenate([it, np.asarray(itw)[None]])
    best = int(np.argmin(sse))
    hull_c = c[best]  # [m, K]
    coefs = np.zeros((k, n))
    coefs[:, first[hull]] = hull_c.T  # each archetype as a mixture of (first occurrences of) data points
    arche = coefs @ x  # [K, d] in the data's units
    # the weights of each point: exact simplex projection on the archetypes (in the fitted, scaled space)
    with jax.enable_x64(True):
        w_u = np.asarray(simplex_lstsq(jnp.asarray(uniq), jnp.asarray(hull_c.T @ uniq[hull])))
    w = w_u[inverse]
    rss = float(np.sum((x - w @ arche) ** 2))
    tss = float(np.sum((x - mean) ** 2))
    restart_rss = np.asarray(sse) * (float(unit[0] ** 2) if scale == "global" else 1.0)
    return AAFit(k=k, archetypes=arche, weights=w, coefs=coefs, rss=rss,
                 explained_variance=1.0 - rss / tss if tss > 0 else 1.0, iterations=int(it[best]),
                 restart_rss=restart_rss, hull_c=hull_c, unique_s=w_u.T)


class ArchetypalAnalysis:
    """A scikit-learn-style front end: ``fit(X)``, ``transform(X)`` (convex weights), ``fit_transform``.

    Attributes after ``fit``: ``archetypes_`` [K, d], ``weights_`` [n, K], ``coefs_`` [K, n], ``rss_``,
    ``explained_variance_``, ``fit_`` (the :class:`AAFit`).
    """

    def __init__(self, n_archetypes: int = 3, restarts: int = 8, max_iter: int = 500, tol: float = 1e-6,
                 scale: str = "global", seed: int = 0):
        self.n_archetypes, self.restarts, self.max_iter, self.tol = n_archetypes, restarts, max_iter, tol
        self.scale, self.seed = scale, seed

    def fit(self, x) -> "ArchetypalAnalysis":
        f = fit_archetypes(x, self.n_archetypes, self.restarts, self.max_iter, self.tol, self.scale, self.seed)
        self.fit_ = f
        self.archetypes_, self.weights_, self.coefs_ = f.archetypes, f.weights, f.coefs
        self.rss_, self.explained_variance_ = f.rss, f.explained_variance
        self.n_features_in_ = f.archetypes.shape[1]
        return self

    def transform(self, x) -> np.ndarray:
        if not hasattr(self, "fit_"):
            raise AAError("call fit before transform")
        x = _check_data(x)
        if x.shape[1] != self.n_features_in_:
            raise AAError(f"data have {x.shape[1]} features; the archetypes were fitted on {self.n_features_in_}")
        return align(x, self.archetypes_)

    def fit_transform(self, x) -> np.ndarray:
        return self.fit(x).weights_


def align(x, archetypes) -> np.ndarray:
    """Convex weights [n, K] of points ``x`` [n, d] against ``archetypes`` [K, d] (exact, float64)."""
    a = np.asarray(archetypes, np.float64)
    x = np.asarray(x, np.float64)
    if x.shape[-1] != a.shape[-1]:
        raise AAError(f"points have {x.shape[-1]} features but the archetypes have {a.shape[-1]}")
    with jax.enable_x64(True):
        return np.asarray(simplex_lstsq(jnp.asarray(x), jnp.asarray(a)))


def explained_variance_curve(x, ks=range(1, 9), **kwargs) -> dict[int, AAFit]:
    """Fit every K in ``ks``: {K: AAFit} (the elbow plot's data)."""
    x = _check_data(x)
    fits, prev = {}, None
    for k in sorted(int(k) for k in ks if k <= len(x)):
        prev = fits[k] = fit_archetypes(x, k, warm_start=prev, **kwargs)
    return fits


# ------------------------------------------------------------------------------------------------ plots

def plot_explained_variance(fits: dict[int, AAFit], path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ks = sorted(fits)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    ax.plot(ks, [fits[k].explained_variance for k in ks], "o-")
    ax.set_xlabel("number of archetypes K")
    ax.set_ylabel("explained variance (centred)")
    ax.set_ylim(min(0.0, min(fits[k].explained_variance for k in ks)), 1.02)
    ax.grid(alpha=0.3)
    ax.set_title("Archetypal analysis: explained variance by K")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_simplex(weights: np.ndarray, path, labels=None, color=None, title: str = "") -> None:
    """The points' convex weights on the simplex: a ternary plot for K = 3 (polygon corners for other K)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = weights.shape[1]
    ang = np.pi / 2 + 2 * np.pi * np.arange(k) / k
    corners = np.stack([np.cos(ang), np.sin(ang)], 1)
    xy = weights @ corners
    fig, ax = plt.subplots(figsize=(5.5, 5.2))
    ax.fill(*corners.T, facecolor="none", edgecolor="k", lw=1)
    sc = ax.scatter(xy[:, 0], xy[:, 1], s=5, alpha=0.5, c=color, cmap="viridis")
    for i, (x, y) in enumerate(corners):
        ax.annotate(labels[i] if labels else f"A{i + 1}", (x * 1.1, y * 1.1), ha="center", va="center")
    if color is not None:
        fig.colorbar(sc, ax=ax, shrink=0.7, label="score")
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
