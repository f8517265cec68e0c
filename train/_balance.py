"""The paper's balancing of the training set (METHOD.md 7): interpolate, score, draw uniform categories.

1. Pairs: every pair of p-tools whose distance (in the p-tool space standardised per
   dimension over the set) is below the mean nearest-neighbour distance, excluding
   exact duplicates and pairs whose grasp or action kinds (``t``) differ (interpolating
   the discrete kind gives no valid p-tool). More than ``max_pairs`` pairs -> a random subset.
2. Candidates: ``samples_per_pair`` (100) evenly spaced interior points on each pair's
   segment. All numbers are interpolated linearly except the bending ``k``, which is
   interpolated as curvature ``1/k`` (0 = not bent), so bent -> unbent passes through
   mild bends instead of radius-0 ones.
3. Keep candidates inside :data:`VALID_RANGES` (:func:`valid_ptools`).
4. Score them with the first GP, draw ``n`` with near-uniform predicted categories
   (:func:`draw_balanced`). The caller labels them (simulates) and fits the final GP.
"""

from __future__ import annotations

import math
import warnings
from typing import Callable, NamedTuple

import jax
import numpy as np

__all__ = ["VALID_RANGES", "BalanceResult", "valid_ptools", "close_pairs", "interpolate_pairs", "draw_balanced",
           "balanced_candidates"]

_SCALES = (0, 1, 2, 9, 10, 11)
_SHAPES = (3, 4, 12, 13)
_TAPERS = (5, 6, 14, 15)
_BENDS = (7, 16)
_KINDS = (8, 17)
_GA = (18, 19, 20)
_ANGLES = (21, 22, 23)
_MASS = 24

#: Valid p-tool parameter ranges (inclusive), p-tool layout of ``ptool_jax._ptool``:
#: scales a1 a2 a3 in m; shape exponents in the fitter's bounds; tapering in [-1, 1];
#: bending k = 0 (none) or |k| >= a1 / 0.9 m (the fitter's |curvature| a1 <= 0.9);
#: kind t in {-1, 0}; grasp->action vector within 1 m per axis; ZYZ angles in [-pi, pi];
#: mass in kg.
VALID_RANGES: dict[str, tuple[float, float]] = {
    "scale_m": (1e-4, 1.0),
    "shape": (0.1, 2.0),
    "taper": (-1.0, 1.0),
    "bend_min_radius_over_a1": (1.0 / 0.9, math.inf),
    "kind": (-1.0, 0.0),
    "ga_vec_m": (-1.0, 1.0),
    "angle_rad": (-math.pi, math.pi),
    "mass_kg": (1e-4, 50.0),
}


class BalanceResult(NamedTuple):
    """Outcome of :func:`balanced_candidates`.

    vectors: ``(N, 25)`` drawn p-tools.  predicted: ``(N,)`` first-GP outputs.
    categories: ``(N,)`` their predicted categories 1..4.
    counts: ``(4,)`` drawn per category.  available: ``(4,)`` valid candidates per category.
    n_pairs, n_candidates, n_valid: pairs used, candidates made, candidates in range.
    warnings: tuple of messages (short categories, ...).
    """

    vectors: np.ndarray
    predicted: np.ndarray
    categories: np.ndarray
    counts: np.ndarray
    available: np.ndarray
    n_pairs: int
    n_candidates: int
    n_valid: int
    warnings: tuple


def _within(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (x >= lo) & (x <= hi)


def valid_ptools(vectors: np.ndarray) -> np.ndarray:
    """``(K,)`` bool: p-tool vectors ``(K, 25)`` inside :data:`VALID_RANGES` (and finite)."""
    v = np.asarray(vectors, np.float64)
    R = VALID_RANGES
    ok = np.all(np.isfinite(v), -1)
    ok &= np.all(_within(v[:, _SCALES], *R["scale_m"]), -1)
    ok &= np.all(_within(v[:, _SHAPES], *R["shape"]), -1)
    ok &= np.all(_within(v[:, _TAPERS], *R["taper"]), -1)
    ok &= np.all((v[:, _KINDS] == -1.0) | (v[:, _KINDS] == 0.0), -1)
    for b, a1 in ((7, 0), (16, 9)):
        k = np.abs(v[:, b])
        ok &= (k == 0.0) | (k >= R["bend_min_radius_over_a1"][0] * v[:, a1])
    ok &= np.all(_within(v[:, _GA], *R["ga_vec_m"]), -1)
    ok &= np.all(_within(v[:, _ANGLES], *R["angle_rad"]), -1)
    ok &= _within(v[:, _MASS], *R["mass_kg"])
    return ok


def close_pairs(vectors: np.ndarray, *, chunk: int = 1024) -> tuple[np.ndarray, float]:
    """Pairs ``(P, 2)`` (i < j) closer than the mean nearest-neighbour distance, and that distance.

    Distances in the p-tool space standardised per dimension over ``vectors (n, 25)``
    (constant dims unscaled). Exact duplicates and pairs of different kinds are left out.
    """
    v = np.asarray(vectors, np.float64)
    s = v.std(0)
    z = (v - v.mean(0)) / np.where(s > 0, s, 1.0)
    n = z.shape[0]
    z2 = np.sum(z * z, 1)
    nn = np.empty(n)
    rows = []
    for st in range(0, n, chunk):
        d2 = np.maximum(z2[st:st + chunk, None] + z2[None] - 2.0 * z[st:st + chunk] @ z.T, 0.0)
        d2[np.arange(d2.shape[0]), np.arange(st, st + d2.shape[0])] = np.inf
        nn[st:st + chunk] = np.sqrt(d2.min(1))
        rows.append(d2)
    mean_nn = float(np.mean(nn))
    pairs = []
    for st, d2 in zip(range(0, n, chunk), rows):
        i, j = np.nonzero((d2 < mean_nn**2) & (d2 > 1e-24))
        i = i + st
        keep = (i < j) & np.all(v[i][:, _KINDS] == v[j][:, _KINDS], -1)
        pairs.append(np.stack([i[keep], j[keep]], 1))
    return (np.concatenate(pairs) if pairs else np.zeros((0, 2), int)), mean_nn


def interpolate_pairs(vectors: np.ndarray, pairs: np.ndarray, samples_per_pair: int = 100) -> np.ndarray:
    """``(P * S, 25)`` points ``(1 - s) v_i + s v_j``, ``s = 1..S / (S + 1)``; bending as curvature."""
    v = np.asarray(vectors, np.float64)
    s = (np.arange(1, samples_per_pair + 1) / (samples_per_pair + 1))[None, :, None]
    a, b = v[pairs[:, 0]][:, None, :], v[pairs[:, 1]][:, None, :]
    out = (1.0 - s) * a + s * b
    for k in _BENDS:
        ca = np.where(a[..., k] != 0, 1.0 / np.where(a[..., k] != 0, a[..., k], 1.0), 0.0)
        cb = np.where(b[..., k] != 0, 1.0 / np.where(b[..., k] != 0, b[..., k], 1.0), 0.0)
        c = (1.0 - s[..., 0]) * ca + s[..., 0] * cb
        out[..., k] = np.where(c != 0, 1.0 / np.where(c != 0, c, 1.0), 0.0)
    return out.reshape(-1, v.shape[1])


def draw_balanced(key: jax.Array, categories: np.ndarray, n: int, *, n_categories: int = 4,
                  tolerance: float = 0.05) -> tuple[np.ndarray, tuple]:
    """Indices ``(min(n, len),)`` drawing ``n`` items with near-uniform categories (1..n_categories).

    Each category gets ``n / n_categories`` (remainder spread so no two differ by more
    than one, well within ``tolerance``). A category with too few items gives all it has
    and the shortfall is spread over the others (water-filling); that breaks the balance,
    and a warning message says so (returned, and raised as ``UserWarning``).
    """
    categories = np.asarray(categories)
    avail = np.array([np.sum(categories == c) for c in range(1, n_categories + 1)])
    n = int(min(n, avail.sum()))
    quota = np.zeros(n_categories, int)
    left = n
    open_ = avail > 0
    while left > 0 and open_.any():  # water-filling
        share = max(left // int(open_.sum()), 1)
        for c in np.flatnonzero(open_):
            take = min(share, avail[c] - quota[c], left)
            quota[c] += take
            left -= take
            if quota[c] >= avail[c]:
                open_[c] = False
            if left == 0:
                break
    msgs = []
    if quota.max() > (1.0 + tolerance) * max(quota.min(), 1):
        short = [f"category {c + 1}: {avail[c]} available" for c in range(n_categories) if quota[c] < quota.max()]
        msgs.append(f"balancing: not enough candidates for uniform categories ({'; '.join(short)}); drew "
                    f"{quota.tolist()} per category (more than {tolerance:.0%} apart)")
        warnings.warn(msgs[-1], stacklevel=2)
    keys = jax.random.split(key, n_categories)
    idx = []
    for c in range(n_categories):
        members = np.flatnonzero(categories == c + 1)
        if quota[c]:
            idx.append(members[np.asarray(jax.random.choice(keys[c], members.size, (quota[c],), replace=False))])
    return (np.sort(np.concatenate(idx)) if idx else np.zeros(0, int)), tuple(msgs)


def balanced_candidates(
    key: jax.Array,
    vectors: np.ndarray,
    predict: Callable[[np.ndarray], np.ndarray],
    thresholds,
    *,
    n: int = 5000,
    samples_per_pair: int = 100,
    max_pairs: int = 2000,
    tolerance: float = 0.05,
) -> BalanceResult:
    """Interpolated, valid, first-GP-scored p-tools drawn with near-uniform categories.

    Args:
      key: PRNG key (pair subset, draws).
      vectors: ``(n0, 25)`` the labelled training p-tools (not the holdout).
      predict: ``vectors (K, 25) -> (K,)`` raw outputs of the first GP.
      thresholds: ``(3,)`` the task's category thresholds.
      n: p-tools to draw (5000 in the paper).
      max_pairs: cap on the number of pairs (a random subset beyond it): candidates
        cost a feature evaluation each (about 1e4 per second here).
    """
    from ._task_function import categorise

    k_pairs, k_draw = jax.random.split(key)
    pairs, _ = close_pairs(vectors)
    n_all_pairs = pairs.shape[0]
    if n_all_pairs > max_pairs:
        pairs = pairs[np.sort(np.asarray(jax.random.choice(k_pairs, n_all_pairs, (max_pairs,), replace=False)))]
    cand = interpolate_pairs(vectors, pairs, samples_per_pair)
    valid = valid_ptools(cand)
    cand_v = cand[valid]
    msgs = []
    if n_all_pairs > max_pairs:
        msgs.append(f"{n_all_pairs} close pairs; used a random {max_pairs}")
    if cand_v.shape[0] == 0:
        raise ValueError("balancing: no valid interpolated candidates (no close pairs of the same kinds?)")
    pred = np.asarray(predict(cand_v), np.float64)
    cats = categorise(pred, thresholds)
    idx, m = draw_balanced(k_draw, cats, n, tolerance=tolerance)
    msgs += list(m)
    if idx.size < n:
        msgs.append(f"balancing: only {idx.size} valid candidates for the {n} requested")
        warnings.warn(msgs[-1], stacklevel=2)
    avail = np.array([np.sum(cats == c) for c in range(1, 5)])
    counts = np.array([np.sum(cats[idx] == c) for c in range(1, 5)])
    return BalanceResult(cand_v[idx], pred[idx], cats[idx], counts, avail, int(pairs.shape[0]), int(cand.shape[0]),
                         int(valid.sum()), tuple(msgs))
