"""Archetypal analysis (PCHA) and the exact simplex-constrained least squares used for alignment."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

from jaxcook.styles.archetypes import AAError, ArchetypalAnalysis, align, fit_archetypes
from jaxcook.styles.simplex import face_masks, project, simplex_projector

PLANTED = np.array([[20.0, 2.0, 1.0, 1.0], [2.0, 18.0, 6.0, 1.0], [3.0, 4.0, 15.0, 12.0]])


def _planted_data(n=300, seed=0):
    rng = np.random.default_rng(seed)
    w = rng.dirichlet(np.ones(3), n)
    w[:3] = np.eye(3)  # the archetypes themselves are in the data
    return w @ PLANTED, w


def _slsqp(x, a):
    k = a.shape[0]
    res = minimize(lambda v: np.sum((x - v @ a) ** 2), np.ones(k) / k, jac=lambda v: -2 * a @ (x - v @ a),
                   bounds=[(0, 1)] * k, constraints=[{"type": "eq", "fun": lambda v: v.sum() - 1}],
                   method="SLSQP", options={"ftol": 1e-15, "maxiter": 1000})
    return res.x, res.fun


def test_alignment_matches_a_qp_solver_on_random_cases():
    rng = np.random.default_rng(1)
    with jax.enable_x64(True):
        for _ in range(40):
            d = int(rng.integers(2, 6))
            k = int(rng.integers(1, d + 2))  # affinely independent archetypes: a unique optimum
            a = rng.normal(size=(k, d))
            x = rng.normal(size=(d,)) * 2
            w = np.asarray(project(simplex_projector(a), jnp.asarray(x)))
            ref, f_ref = _slsqp(x, a)
            assert w.min() >= 0 and abs(w.sum() - 1) < 1e-12
            np.testing.assert_allclose(w, ref, atol=1e-6)
            assert np.sum((x - w @ a) ** 2) <= f_ref + 1e-12
        # more archetypes than dimensions + 1: weights are not unique, the residual still is optimal
        a = rng.normal(size=(6, 2))
        for x in rng.normal(size=(10, 2)) * 3:
            w = np.asarray(project(simplex_projector(a), jnp.asarray(x)))
            assert np.sum((x - w @ a) ** 2) <= _slsqp(x, a)[1] + 1e-9


def test_alignment_is_jitted_batched_and_exact_on_vertices_and_inside():
    proj = simplex_projector(PLANTED, dtype=np.float32)
    pts = jnp.asarray(np.concatenate([PLANTED, [PLANTED.mean(0)], [[100.0, 0, 0, 0]]]), jnp.float32)
    w = np.asarray(jax.jit(jax.vmap(lambda p: project(proj, p)))(pts))
    np.testing.assert_allclose(w[:3], np.eye(3), atol=1e-5)
    np.testing.assert_allclose(w[3], [1 / 3] * 3, atol=1e-5)
    assert w[4].argmax() == 0 and abs(w[4].sum() - 1) < 1e-5  # far outside: the nearest face
    assert face_masks(3).shape == (7, 3)


def test_pcha_recovers_planted_archetypes():
    x, w_true = _planted_data()
    fit = fit_archetypes(x, 3, restarts=4)
    assert fit.explained_variance > 0.999
    perm = min(itertools.permutations(range(3)), key=lambda p: np.abs(fit.archetypes[list(p)] - PLANTED).sum())
    np.testing.assert_allclose(fit.archetypes[list(perm)], PLANTED, atol=0.05)
    np.testing.assert_allclose(fit.weights[:, list(perm)], w_true, atol=0.01)
    np.testing.assert_allclose(fit.weights.sum(1), 1.0, atol=1e-9)
    assert (fit.coefs >= 0).all() and np.allclose(fit.coefs.sum(1), 1.0)  # archetypes: mixtures of points


def test_explained_variance_rises_with_k_and_fit_is_scale_free():
    x, _ = _planted_data(seed=2)
    x = x + np.random.default_rng(3).normal(0, 0.8, x.shape)
    fits = {k: fit_archetypes(x, k, restarts=3) for k in (1, 2, 3)}
    ev = [fits[k].explained_variance for k in (1, 2, 3)]
    assert abs(ev[0]) < 1e-6 and ev[0] < ev[1] < ev[2] < 1.0  # K=1: the archetype is (near) the mean
    big = fit_archetypes(x * 1e4 + 7.0, 3, restarts=3)  # same problem, other units: same answer
    assert abs(big.explained_variance - ev[2]) < 1e-6
    np.testing.assert_allclose(big.weights, fits[3].weights, atol=1e-4)


def test_fit_transform_api_and_bad_input():
    x, _ = _planted_data()
    aa = ArchetypalAnalysis(n_archetypes=3, restarts=2)
    w = aa.fit_transform(x)
    np.testing.assert_allclose(aa.transform(x[:10]), w[:10], atol=1e-8)
    np.testing.assert_allclose(align(x[:10], aa.archetypes_), w[:10], atol=1e-8)
    with pytest.raises(AAError, match="K=400 archetypes need"):
        fit_archetypes(x, 400)
    bad = x.copy()
    bad[5, 2] = np.nan
    with pytest.raises(AAError, match="NaN or infinite values \\(first at row 5, feature 2\\)"):
        fit_archetypes(bad, 3)
    with pytest.raises(AAError, match="3 features; the archetypes were fitted on 4"):
        aa.transform(x[:, :3])
    with pytest.raises(AAError, match="unknown scale"):
        fit_archetypes(x, 2, scale="minmax")
    with pytest.raises(AAError, match="call fit"):
        ArchetypalAnalysis().transform(x)
