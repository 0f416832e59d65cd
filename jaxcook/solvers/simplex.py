"""Simplex-constrained least squares: the convex weights of a point against K archetypes, exactly.

``min_w ||x - A^T w||^2  s.t.  w >= 0, sum(w) = 1`` with ``A`` the [K, d] archetypes (rows). The optimum lies in
the relative interior of one face of the simplex, where it is the affine least-squares solution on that face.
On a face F that solution is *linear* in ``r = A x + c``: ``w = M_F r + b_F`` with ``M_F = P - u u^T / (1^T u)``,
``b_F = u / (1^T u)``, ``P = inv(G_FF + c)`` (zero off the face), ``u = P 1``, ``G = A A^T``; adding the
constant ``c`` to G and r changes the objective only by a constant on the simplex but makes ``G_FF + c``
invertible for every affinely independent face (Carathéodory: the optimum is on one). So
:func:`simplex_projector` precomputes ``M_F, b_F`` for all ``2^K - 1`` faces once per set of archetypes (on the
host, numpy float64), as affine maps of the point together with each face's optimality (KKT) score, and
projecting a point is one small matrix product and a max over faces. Exact up to rounding, no iterations;
batched over points; no LAPACK inside ``jit``/``vmap`` (on CPU that can deadlock), so it runs inside a vmapped
policy.
"""

from __future__ import annotations

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


def face_masks(k: int) -> np.ndarray:
    """bool [2^k - 1, k]: every nonempty subset of the k vertices."""
    return np.array([m for m in itertools.product([False, True], repeat=k) if any(m)], bool)


@struct.dataclass
class SimplexProjector:
    """Precomputed per-face solutions for one set of archetypes (a pytree: pass it as policy params).

    For every face f both the face's affine least-squares weights and its optimality score are affine in the
    point: ``[W | S] = x @ lin + const`` with ``W`` [F, K] the weights and ``S`` [F, K] the score entries.
    """

    archetypes: jax.Array  # [K, d]
    lin: jax.Array  # [d, 2 F K]
    const: jax.Array  # [2 F K]


def _face_solution(gs: np.ndarray, mask: np.ndarray, rcond: float = 1e-10):
    """(M, b) with the face's affine least-squares weights ``w = M r' + b`` (``r' = A x + c``), or None when
    the face's archetypes are affinely dependent (never needed: the optimum lies on an independent face)."""
    k = gs.shape[0]
    idx = np.nonzero(mask)[0]
    sub = gs[np.ix_(idx, idx)]
    ev = np.linalg.eigvalsh(sub)
    if ev.min() <= rcond * max(ev.max(), 1e-300):
        return None
    p = np.zeros((k, k))
    p[np.ix_(idx, idx)] = np.linalg.inv(sub)
    u = p @ np.ones(k)
    denom = u.sum()
    return p - np.outer(u, u) / denom, u / denom


def simplex_projector(archetypes, dtype=np.float64) -> SimplexProjector:
    """Per-face affine maps for archetypes [K, d], computed once on the host in float64.

    A face's solution ``w_f`` is the optimum exactly when it is feasible (``w_f >= 0`` on the face) and the
    KKT condition holds off the face: ``g_j >= mu`` for every vertex j outside it, where ``g = G w - A x`` is
    half the gradient and ``mu`` its common value on the face. The score entries are ``w_fk`` for k on the
    face and ``(g_j - mu) / s`` off it (``s`` = the mean squared archetype norm, so both are unitless); the
    optimal face is the one whose smallest entry is largest (>= 0, the others are negative). The KKT test
    needs no residuals, which in float32 would cancel badly (``||x||^2`` against ``2 w.r``).
    """
    a = np.asarray(archetypes, np.float64)
    if a.ndim != 2 or a.shape[0] < 1:
        raise ValueError(f"archetypes must be [K, d] with K >= 1, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("archetypes contain NaN or inf")
    k, d = a.shape
    g = a @ a.T
    c = max(float(np.trace(g)) / k, 1e-12)
    gs = g + c
    faces = face_masks(k)
    nf = len(faces)
    # affine maps in x: r' = A x + c 1  ->  w = M (A x + c 1) + b = (M A) x + (c M 1 + b)
    w_lin, w_const = np.zeros((nf, k, d)), np.zeros((nf, k))
    s_lin, s_const = np.zeros((nf, k, d)), np.zeros((nf, k))
    for f, mask in enumerate(faces):
        sol = _face_solution(gs, mask)
        if sol is None:  # never the optimum: a constant score of -1 keeps it out
            s_const[f] = -1.0
            continue
        m, b = sol
        w_lin[f], w_const[f] = m @ a, c * m.sum(1) + b
        # g = G w - A x, affine in x; mu = g at the face's first vertex
        g_lin, g_const = g @ w_lin[f] - a, g @ w_const[f]
        i0 = int(np.nonzero(mask)[0][0])
        off = ~mask
        s_lin[f] = np.where(off[:, None], (g_lin - g_lin[i0]) / c, w_lin[f])
        s_const[f] = np.where(off, (g_const - g_const[i0]) / c, w_const[f])
    lin = np.concatenate([w_lin.reshape(nf * k, d), s_lin.reshape(nf * k, d)]).T
    const = np.concatenate([w_const.reshape(-1), s_const.reshape(-1)])
    return SimplexProjector(archetypes=jnp.asarray(a, dtype), lin=jnp.asarray(lin, dtype),
                            const=jnp.asarray(const, dtype))


def project(proj: SimplexProjector, x: jax.Array) -> jax.Array:
    """Convex weights [..., K] of points ``x`` [..., d] (pure jnp: jit/vmap freely).

    One small matrix product gives every face's weights and score; the face with the largest smallest score
    entry is taken (faces tied exactly are averaged: each reconstructs the same nearest point). No residuals,
    no gathers, no reductions over the small axes: on XLA's CPU backend a batched contraction such as
    ``...fk,kj,...fj->...f`` runs as one tiny product per point, and a size-3 minor axis does not vectorise;
    the rows of the [2 F K, N] product (points on the minor axis) do.

    Every step works on whole [F, N] / [K, N] slabs of that product (points still minor), and the weights
    come out [K, N], transposed only at the end. Written instead as 4 K scalar-row expressions stacked on a
    last axis (as until 2026-12-24), XLA fused them all into one loop over the [N, K] output that ran 100x
    slower at N = 512-1024 (77 ms for 1,024 points on 2 CPU cores, against under 1 ms; the values are the
    same bit for bit, tested). Each weight is divided by its point's total row by row: ``w / total`` over
    a broadcast lets XLA multiply by the reciprocal instead, which changes the last bit.
    """
    k = proj.archetypes.shape[0]
    nf = proj.const.shape[0] // (2 * k)
    batch = x.shape[:-1]
    xt = x.reshape(-1, x.shape[-1]).T  # [d, N]: points on the minor axis, so every row below is contiguous
    out = proj.lin.T @ xt + proj.const[:, None]  # [2 F K, N]: weights (face-major), then scores
    n = out.shape[-1]
    face_w = out[: nf * k].reshape(nf, k, n)  # [F, K, N]
    face_s = out[nf * k:].reshape(nf, k, n)
    scores = functools.reduce(jnp.minimum, [face_s[:, j] for j in range(k)])  # [F, N]
    best = functools.reduce(jnp.maximum, [scores[f] for f in range(nf)])  # [N]
    picks = (scores >= best).astype(out.dtype)  # [F, N]
    w = jnp.maximum(sum(picks[f] * face_w[f] for f in range(nf)), 0.0)  # [K, N]
    total = jnp.maximum(sum(w[j] for j in range(k)), jnp.finfo(out.dtype).tiny)  # [N]
    return jnp.stack([w[j] / total for j in range(k)]).T.reshape(batch + (k,))


def simplex_lstsq(x, archetypes) -> jax.Array:
    """Convex weights [..., K] of points ``x`` [..., d] against ``archetypes`` [K, d] (rows)."""
    dtype = jnp.asarray(0.0).dtype  # float64 under jax.enable_x64, else float32
    proj = simplex_projector(archetypes, dtype=dtype)
    return project(proj, jnp.asarray(x, dtype))
