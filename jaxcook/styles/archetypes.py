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
    m = jnp.clip(m, 0.0, None)
    return m / (m.sum(axis=0, keepdims=True) + jnp.finfo(m.dtype).eps)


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
         c_init: jax.Array | None = None, s_init: jax.Array | None = None):
    """One PCHA fit of ``xt`` [d, n] (points as columns). Returns ``(C [n, K], S [K, n], sse, iterations)``.
    ``c_init`` [n, K] / ``s_init`` [K, n] replace the FurthestSum / random start (a warm start from fewer
    archetypes: the SSE starts at that fit's and PCHA never raises it)."""
    d, n = xt.shape
    dtype = xt.dtype
    sst = jnp.sum(xt * xt)
    k_first, k_s = jax.random.split(key)
    first = jax.random.randint(k_first, (), 0, n)
    if c_init is None:
        c = jax.nn.one_hot(furthest_sum(xt.T, k, first), n, dtype=dtype).T  # [n, K]
    else:
        c = c_init.astype(dtype)
    xc = xt @ c
    s = -jnp.log(jax.random.uniform(k_s, (k, n), dtype, minval=1e-12, maxval=1.0))
    s = s / s.sum(axis=0, keepdims=True)
    if s_init is not None:
        s = s_init.astype(dtype)
    accept = 1.0 + 1e-9

    def line_search(step, sse_old, candidate, current):
        """PCHA's step rule with one try per inner step: accept and grow the step x1.2 if the SSE did not
        rise, else keep the current point and halve the step (the retry is the next inner step). No nested
        loop, so restarts vmap without masking."""
        val, sse = candidate(step)
        ok = sse <= sse_old * accept
        val = jax.tree.map(lambda a, b: jnp.where(ok, a, b), val, current)
        return val, jnp.where(ok, sse, sse_old), jnp.where(ok, step * 1.2, step / 2.0)

    def s_block(s, mu, sse, xctx, ctxtxc):
        def one(_, st):
            s, mu, sse = st
            g = (ctxtxc @ s - xctx) / (sst / n)
            g = g - jnp.sum(g * s, axis=0, keepdims=True)

            def cand(m):
                s_new = _project_cols(s - m * g)
                return s_new, _sse(sst, xctx, ctxtxc, s_new)

            s, sse, mu = line_search(mu, sse, cand, s)
            return s, mu, sse

        return jax.lax.fori_loop(0, inner, one, (s, mu, sse))

    def c_block(c, mu, sse, s):
        xst = xt @ s.T  # [d, K]
        sst_k = s @ s.T
        xtxst = xt.T @ xst  # [n, K]

        def one(_, st):
            c, mu, sse = st
            xc = xt @ c
            g = (xt.T @ (xc @ sst_k) - xtxst) / sst
            g = g - jnp.sum(g * c, axis=0, keepdims=True)

            def cand(m):
                c_new = _project_cols(c - m * g)
                xc_new = xt @ c_new
                sse_new = sst - 2.0 * jnp.sum(xc_new * xst) + jnp.sum((xc_new.T @ xc_new) * sst_k)
                return c_new, sse_new

            c, sse, mu = line_search(mu, sse, cand, c)
            return c, mu, sse

        return jax.lax.fori_loop(0, inner, one, (c, mu, sse))

    xctx = xc.T @ xt
    ctxtxc = xc.T @ xc
    sse0 = _sse(sst, xctx, ctxtxc, s)
    s, mu_s, sse = jax.lax.fori_loop(0, 25 // inner + 1, lambda i, st: s_block(*st, xctx, ctxtxc),
                                     (s, jnp.asarray(1.0, dtype), sse0))

    def cond(st):
        _, _, _, _, sse, sse_old, it = st
        return (it < max_iter) & (jnp.abs(sse_old - sse) >= tol * jnp.abs(sse)) & (sse > 1e-12 * sst)

    def body(st):
        c, s, mu_c, mu_s, sse, _, it = st
        sse_old = sse
        c, mu_c, sse = c_block(c, mu_c, sse, s)
        xc = xt @ c
        s, mu_s, sse = s_block(s, mu_s, sse, xc.T @ xt, xc.T @ xc)
        return c, s, mu_c, mu_s, sse, sse_old, it + 1

    st = (c, s, jnp.asarray(1.0, dtype), mu_s, sse, sse + 2 * jnp.abs(sse) + 1.0, 0)
    c, s, _, _, sse, _, it = jax.lax.while_loop(cond, body, st)
    # the final S is the exact convex projection of each point on the archetypes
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


def fit_archetypes(x, k: int, restarts: int = 8, max_iter: int = 500, tol: float = 1e-6, scale: str = "global",
                   seed: int = 0, warm_start: AAFit | None = None) -> AAFit:
    """Fit K archetypes to ``x`` [n, d]; keeps the best of ``restarts`` vmapped PCHA runs (plus, given a fit with
    fewer archetypes, one run started from its archetypes and the points farthest from them)."""
    x = _check_data(x)
    n, d = x.shape
    if not 1 <= k <= n:
        raise AAError(f"K={k} archetypes need 1 <= K <= the number of points ({n})")
    z, mean, unit = _prepare(x, scale)
    with jax.enable_x64(True):
        zt = jnp.asarray(z.T, jnp.float64)
        keys = jax.random.split(jax.random.PRNGKey(seed), restarts)
        c, s, sse, it = jax.vmap(lambda kk: pcha(zt, k, kk, max_iter=max_iter, tol=tol))(keys)
        c, s, sse, it = (np.asarray(v) for v in (c, s, sse, it))
        if warm_start is not None and 0 < warm_start.k < k:
            c0 = warm_start.coefs.T  # [n, K0]
            resid = np.sum((z - warm_start.weights @ (warm_start.coefs @ z)) ** 2, axis=1)
            extra = np.argsort(-resid)[: k - warm_start.k]  # the worst-explained points start the new archetypes
            c0 = np.concatenate([c0, np.eye(n)[:, extra]], axis=1)
            s0 = np.concatenate([warm_start.weights.T, np.zeros((k - warm_start.k, n))], axis=0)
            cw, sw, ssew, itw = pcha(zt, k, keys[0], max_iter=max_iter, tol=tol, c_init=jnp.asarray(c0),
                                     s_init=jnp.asarray(s0))
            c = np.concatenate([c, np.asarray(cw)[None]])
            sse = np.concatenate([sse, np.asarray(ssew)[None]])
            it = np.concatenate([it, np.asarray(itw)[None]])
    best = int(np.argmin(sse))
    arche = c[best].T @ x  # [K, d] convex combinations of the original points
    # the weights of each point: exact simplex projection on the archetypes (in the fitted, scaled space)
    with jax.enable_x64(True):
        w = np.asarray(simplex_lstsq(jnp.asarray(z), jnp.asarray(c[best].T @ z)))
    recon = w @ arche
    rss = float(np.sum((x - recon) ** 2))
    tss = float(np.sum((x - mean) ** 2))
    scale2 = (unit**2)
    restart_rss = np.asarray(sse) * (float(np.mean(scale2)) if scale == "global" else 1.0)
    return AAFit(k=k, archetypes=arche, weights=w, coefs=c[best].T, rss=rss,
                 explained_variance=1.0 - rss / tss if tss > 0 else 1.0, iterations=int(it[best]),
                 restart_rss=restart_rss)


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
