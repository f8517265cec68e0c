"""The blocked nearest-neighbour reductions equal the ones of the whole distance matrix."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ptool_jax import _fit as F
from ptool_jax._nearest import BLOCK, FAR, nearest, pairwise_sq


@pytest.mark.parametrize("K", [BLOCK // 2, 3 * BLOCK, 3 * BLOCK + 37])  # one block, whole blocks, padded
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_blocked_minima_equal_those_of_the_full_matrix(K, dtype):
    rng = np.random.default_rng(K)
    P = jnp.asarray(rng.normal(size=(450, 3)), dtype)
    S = jnp.asarray(rng.normal(size=(K, 3)), dtype)
    w1 = jnp.asarray(rng.random(450) < 0.8, dtype)
    w2 = jnp.zeros(450, dtype).at[7].set(1.0)  # a single valid point: every sample's nearest
    row, j, (c1, c2) = jax.jit(lambda P, S, a, b: nearest(P, S, [a, b], argmin=True))(P, S, w1, w2)
    d2 = np.asarray(pairwise_sq(P, S))
    # |p|^2 + |s|^2 - 2 p.s rounds to a few eps of |p|^2 (~10 here), fused or not
    tol = dict(rtol=1e-6, atol=100 * float(jnp.finfo(dtype).eps))
    np.testing.assert_allclose(row, d2.min(1), **tol)
    np.testing.assert_allclose(d2[np.arange(450), np.asarray(j)], d2.min(1), **tol)  # an index of the minimum
    np.testing.assert_allclose(c1, d2[np.asarray(w1) > 0].min(0), **tol)
    np.testing.assert_allclose(c2, d2[7], **tol)
    assert row.shape == (450,) and c1.shape == (K,)


@pytest.mark.parametrize("N", [BLOCK // 2, 3 * BLOCK, 3 * BLOCK + 11])  # one block, whole blocks (the own
def test_exclude_self_is_the_nearest_other_point(N):  # square masked alone), padded (the whole block masked)
    rng = np.random.default_rng(N)
    P = jnp.asarray(rng.normal(size=(N, 3)))
    row = nearest(P, P, exclude_self=True)[0]
    d2 = np.asarray(pairwise_sq(P, P)) + np.diag(np.full(P.shape[0], FAR))
    np.testing.assert_allclose(row, d2.min(1), rtol=1e-9)
    assert np.all(np.asarray(row) > 0)  # without the exclusion each point would be its own nearest (0)
    # a duplicated point is its copy's nearest other point, at distance 0
    Pd = P.at[N - 1].set(P[0])
    rowd = jax.jit(lambda P: nearest(P, P, exclude_self=True)[0])(Pd)
    assert float(rowd[0]) < 1e-12 and float(rowd[N - 1]) < 1e-12
    np.testing.assert_allclose(rowd[1:N - 1], (np.asarray(pairwise_sq(Pd, Pd)) + np.diag(np.full(N, FAR))).min(1)[1:N - 1],
                               rtol=1e-9)


@pytest.mark.parametrize("n_out", [0, 5, F.MAX_OUTLIERS, F.MAX_OUTLIERS + 1, 300])  # none, few, all gathered, the full pass
def test_scores_with_outliers_equal_those_of_the_full_matrix(n_out):
    rng = np.random.default_rng(n_out)
    P = jnp.asarray(rng.normal(size=(400, 3)), jnp.float32)
    S = jnp.asarray(rng.normal(size=(350, 3)), jnp.float32)
    mask = jnp.asarray(np.arange(400) < 380, jnp.float32)  # 20 padded rows
    inl = np.asarray(mask).copy()
    inl[rng.choice(380, n_out, replace=False)] = 0.0
    score, inlier_score = jax.jit(F._scores)(P, mask, jnp.asarray(inl), S)
    d = np.sqrt(np.asarray(pairwise_sq(P, S), np.float64))
    valid, ins = np.asarray(mask) > 0, inl > 0
    ref = d[valid].min(1).mean() + d[valid].min(0).mean()
    ref_in = d[ins].min(1).mean() + d[ins].min(0).mean()
    np.testing.assert_allclose([score, inlier_score], [ref, ref_in], rtol=2e-5)
    assert (n_out == 0) == bool(np.isclose(ref, ref_in, rtol=1e-6))  # the outliers change the score


@pytest.mark.parametrize("K", [BLOCK // 2, 3 * BLOCK + 37])
def test_argmin_is_the_first_nearest_sample_on_ties(K):
    """On integer coordinates the squared distances are exact and ties are common: the index
    is the first of the minimal samples, within a block and across blocks, as ``np.argmin``."""
    rng = np.random.default_rng(K)
    P = jnp.asarray(rng.integers(0, 4, size=(300, 3)), jnp.float32)
    S = jnp.asarray(rng.integers(0, 4, size=(K, 3)), jnp.float32)
    row, j, _ = jax.jit(lambda P, S: nearest(P, S, argmin=True))(P, S)
    d2 = ((np.asarray(P)[:, None, :] - np.asarray(S)[None, :, :]) ** 2).sum(-1)
    ties = (d2 == d2.min(1, keepdims=True)).sum(1)
    assert ties.max() > 1  # the case this test is for
    np.testing.assert_array_equal(np.asarray(j), d2.argmin(1))
    np.testing.assert_array_equal(np.asarray(row), d2.min(1))
