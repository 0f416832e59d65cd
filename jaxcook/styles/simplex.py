"""Simplex-constrained least squares: the convex weights of a point against K archetypes, exactly.

``min_w ||x - A^T w||^2  s.t.  w >= 0, sum(w) = 1`` with ``A`` the [K, d] archetypes (rows). The optimum lies in
the relative interior of one face of the simplex, where it is the affine least-squares solution on that face.
On a face F that solution is *linear* in ``r = A x + c``: ``w = M_F r + b_F`` with ``M_F = P - u u^T / (1^T u)``,
``b_F = u / (1^T u)``, ``P = inv(G_FF + c)`` (zero off the face), ``u = P 1``, ``G = A A^T``; adding the
constant ``c`` to G and r changes the objective only by a constant on the simplex but makes ``G_FF + c``
invertible for every affinely independent face (Carathéodory: the optimum is on one). So
:func:`simplex_projector` precomputes ``M_F, b_F`` for all ``2^K - 1`` faces once per set of archetypes (on the
host, numpy float64), and projecting a point is a few small matrix products: every face's solution, the
infeasible ones (a negative weight) dropped, the lowest residual kept. Exact up to rounding, no iterations;
batched over points; no LAPACK inside ``jit``/``vmap`` (on CPU that can deadlock), so it runs inside a vmapped
policy.
"""

from __future__ import annotations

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
    """Precomputed per-face solutions for one set of archetypes (a pytree: pass it as policy params)."""

    archetypes: jax.Array  # [K, d]
    gram: jax.Array  # [K, K]
    m: jax.Array  # [F, K, K]
    b: jax.Array  # [F, K]
    shift: jax.Array  # [] the constant c


def simplex_projector(archetypes, dtype=np.float64) -> SimplexProjector:
    a = np.asarray(archetypes, np.float64)
    if a.ndim != 2 or a.shape[0] < 1:
        raise ValueError(f"archetypes must be [K, d] with K >= 1, got shape {a.shape}")
    k = a.shape[0]
    g = a @ a.T
    c = max(float(np.trace(g)) / k, 1e-12)
    gs = g + c
    faces = face_masks(k)
    ms, bs = np.zeros((len(faces), k, k)), np.zeros((len(faces), k))
    for f, mask in enumerate(faces):
        idx = np.nonzero(mask)[0]
        p = np.zeros((k, k))
        p[np.ix_(idx, idx)] = np.linalg.pinv(gs[np.ix_(idx, idx)], rcond=1e-12, hermitian=True)
        u = p @ np.ones(k)
        denom = u.sum()
        if abs(denom) < 1e-300:  # a degenerate face (its archetypes coincide with the origin direction)
            ms[f], bs[f] = 0.0, np.where(mask, 1.0 / mask.sum(), 0.0)
            continue
        ms[f] = p - np.outer(u, u) / denom
        bs[f] = u / denom
    return SimplexProjector(archetypes=jnp.asarray(a, dtype), gram=jnp.asarray(g, dtype),
                            m=jnp.asarray(ms, dtype), b=jnp.asarray(bs, dtype), shift=jnp.asarray(c, dtype))


def project(proj: SimplexProjector, x: jax.Array) -> jax.Array:
    """Convex weights [..., K] of points ``x`` [..., d] (pure jnp: jit/vmap freely)."""
    a = proj.archetypes
    r = x @ a.T  # [..., K]
    w = jnp.einsum("fkj,...j->...fk", proj.m, r + proj.shift) + proj.b  # [..., F, K]
    scale = jnp.maximum(1.0, jnp.max(jnp.abs(w), axis=-1, keepdims=True))
    feasible = jnp.all(w >= -1e-9 * scale, axis=-1)
    w = jnp.clip(w, 0.0, None)
    w = w / jnp.maximum(w.sum(-1, keepdims=True), 1e-30)
    # ||x - A^T w||^2 = ||x||^2 - 2 w.r + w^T G w  (||x||^2 is the same for every face: left out)
    resid = -2.0 * jnp.einsum("...fk,...k->...f", w, r) + jnp.einsum("...fk,kj,...fj->...f", w, proj.gram, w)
    best = jnp.argmin(jnp.where(feasible, resid, jnp.inf), axis=-1)
    return jnp.take_along_axis(w, best[..., None, None], axis=-2)[..., 0, :]


def simplex_lstsq(x, archetypes) -> jax.Array:
    """Convex weights [..., K] of points ``x`` [..., d] against ``archetypes`` [K, d] (rows)."""
    dtype = jnp.asarray(0.0).dtype  # float64 under jax.enable_x64, else float32
    proj = simplex_projector(archetypes, dtype=dtype)
    return project(proj, jnp.asarray(x, dtype))
