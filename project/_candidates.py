"""Candidate p-tools of a cloud (METHOD.md 8, steps 2-3): fits of the seeded clouds, pairs, orientations.

The fit score of a candidate is the symmetric nearest-neighbour distance between the
whole cloud and the union of its two SQs, ``D(P, S_g u S_a) + D(S_g u S_a, P)`` (m):
a p-tool is good when its two parts together explain the tool. (The paper summed the
two seeded fits' own scores, which rewards any two small patches that fit well and
says nothing about whether the pair describes the tool.) It is computed for every
ordered pair from one table of point-to-SQ distances, so all pairs cost one pass.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import ptool_jax as pt
from ptool_jax._aot import exported
from ptool_jax._ptool import ORIENTATION_TOLERANCE, ptool_arrays

#: Resampling grid of the scoring samples (coarser than the sampler's default: the
#: grid dominates the cost of a few hundred samples, and scores need no more).
SCORE_GRID = (24, 48)

__all__ = ["SCORE_GRID", "CandidateSet", "distance_table", "pair_fit_scores", "build_candidates", "candidate_features"]


class CandidateSet(NamedTuple):
    """All candidate p-tools of one cloud (``K`` candidates over ``M`` seeded SQs)."""

    grasp: np.ndarray  # (K,) int, index of the grasp SQ
    action: np.ndarray  # (K,) int, index of the action SQ (== grasp: single-part p-tool)
    orientation: np.ndarray  # (K,) int, index into ptool_jax.alternative_orientations
    fit: np.ndarray  # (K,) m, D(P, S_g u S_a) + D(S_g u S_a, P), lower is better
    vectors: np.ndarray  # (K, 25) p-tool vectors (canonical frame)
    features: np.ndarray  # (K, 31) task-function inputs
    rotation: np.ndarray  # (K, 3, 3) canonical -> cloud
    translation: np.ndarray  # (K, 3) m, grasp centre in the cloud frame
    sqs: pt.Superquadric  # (M,) the seeded fits, cloud frame
    alternatives: pt.Superquadric  # (M, 6) each seeded fit in the 6 action orientations
    sq_scores: np.ndarray  # (M,) m, each seeded fit's own score
    point_distance: np.ndarray  # (M, n) m, cloud point -> nearest surface sample of each SQ
    points: np.ndarray  # (n, 3) the (downsampled) cloud the scores use


@partial(jax.jit, static_argnames=("n_samples",))
def _distance_table(points: jax.Array, mask: jax.Array, sqs: pt.Superquadric, key: jax.Array,
                    n_samples: int = 256) -> tuple[jax.Array, jax.Array]:
    """Point-to-SQ distances for every SQ of a batch.

    Args:
      points: ``(n, 3)`` m; mask: ``(n,)`` 1 = real point.
      sqs: ``(M,)`` batched SQs (cloud frame); key: PRNG key for the surface samples.
    Returns:
      ``(d (M, n), e (M,))``: ``d[j, p]`` the distance of point ``p`` to the nearest of
      ``n_samples`` surface samples of SQ ``j``; ``e[j]`` the mean distance of those
      samples to the cloud's nearest (real) point.
    """
    M = sqs.scale.shape[0]
    keys = jax.random.split(key, M)
    big = jnp.asarray(1e6, points.dtype)

    def one(args):
        sq, k = args
        S = pt.sample_surface(sq, k, n_samples, SCORE_GRID).points
        d2 = jnp.sum((points[:, None, :] - S[None, :, :]) ** 2, axis=-1)  # (n, m)
        d_p = jnp.sqrt(jnp.min(d2, axis=1))
        d_s = jnp.sqrt(jnp.min(jnp.where(mask[:, None] > 0, d2, big), axis=0))
        return d_p, jnp.mean(d_s)

    return jax.lax.map(one, (sqs, keys), batch_size=16)


#: loaded from disk in a fresh process while the compile cache is on (ptool_jax._aot)
distance_table = exported(_distance_table, static_argnames=("n_samples",))


@jax.jit
def pair_fit_scores(d: jax.Array, e: jax.Array, mask: jax.Array, gi: jax.Array, aj: jax.Array) -> jax.Array:
    """Union fit score ``(K,)`` m of SQ pairs ``(gi[k], aj[k])`` from :func:`distance_table`'s output.

    ``D(P, S_g u S_a)`` is the masked mean of ``min(d[g], d[a])``; ``D(S_g u S_a, P)``
    is the mean of the two SQs' ``e`` (equal sample counts).
    """
    w = mask / jnp.sum(mask)

    def one(ga):
        g, a = ga
        return jnp.sum(w * jnp.minimum(d[g], d[a])) + 0.5 * (e[g] + e[a])

    return jax.lax.map(one, (gi, aj), batch_size=1024)


def candidate_features(grasp: pt.Superquadric, action: pt.Superquadric, mass: float, chunk: int = 8192):
    """Vectors ``(K, 25)``, features ``(K, 31)``, rotations ``(K, 3, 3)``, translations ``(K, 3)``
    of the p-tools with these batched grasp/action SQs (cloud frame), in chunks of a fixed size
    (padded) so one compilation serves every cloud (:func:`ptool_jax._ptool.ptool_arrays`).
    Chunks of 512 would be faster (5 ms per call against 148 ms for 8192 rows, so about 0.1 s
    per tool) but round differently in the last bit, which moved a gradient-mode winner on a
    kinect scan (measured 2026-12-22): kept at 8192, so results stay as they were."""
    return ptool_arrays(grasp, action, mass, chunk)


@jax.jit
def _all_orientation_scores_program(sqs, P, M, keys):
    """``(M, 6)`` symmetric distance of each SQ's alternative orientations to its seeded cloud."""
    from ptool_jax._fit import symmetric_distance

    n = P.shape[1]

    def one(sq, pts, msk, key):
        alts = pt.alternative_orientations(sq)
        ks = jax.random.split(key, pt.N_ORIENTATIONS)
        return jax.vmap(lambda a, k: symmetric_distance(pts, msk, pt.sample_surface(a, k, n, SCORE_GRID).points))(
            alts, ks)

    return jax.lax.map(lambda a: one(*a), (sqs, P, M, keys), batch_size=16)


_all_orientation_scores = exported(_all_orientation_scores_program)


def build_candidates(points: np.ndarray, regions: list[np.ndarray], fits: pt.FitResult, mass: float,
                     key: jax.Array, *, max_pairs: int = 2000, n_score_points: int = 1000,
                     tolerance: float = ORIENTATION_TOLERANCE, overlap_tol: float = 0.004,
                     max_overlap: float = 0.5) -> CandidateSet:
    """Every candidate p-tool of a cloud from the fits of its seeded clouds.

    Ordered pairs (grasp i, action j != i) and single-part p-tools (i == j) are scored
    by their union fit; a pair whose parts explain mostly the same points (more than
    ``max_overlap`` of the smaller part's points within ``overlap_tol`` m of both) is one
    part described twice and is dropped; the best ``max_pairs`` are kept, each
    with the alternative orientations of its action SQ whose own fit score stays within
    ``tolerance`` x the original's (METHOD.md 6, 5% rule).

    Args:
      points: ``(N, 3)`` m, the whole cloud; regions: the seeded clouds' point indices.
      fits: batched fits of the seeded clouds (``M`` = len(regions)); mass: kg.
    """
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    k_tab, k_or = jax.random.split(key)
    P, Msk = pt.prepare_clouds([points], n_score_points, seed=int(rng.integers(2**31)))
    P, Msk = jnp.asarray(P[0]), jnp.asarray(Msk[0])
    sqs = fits.sq
    M = sqs.scale.shape[0]
    d, e = distance_table(P, Msk, sqs, k_tab)
    gi, aj = np.meshgrid(np.arange(M), np.arange(M), indexing="ij")
    gi, aj = gi.ravel(), aj.ravel()
    fit = np.asarray(pair_fit_scores(d, e, Msk, jnp.asarray(gi), jnp.asarray(aj)))
    # pairs whose parts cover mostly the same points are one part described twice
    own = np.asarray(d) <= overlap_tol  # (M, n) points each SQ explains
    own = own & (np.asarray(Msk) > 0)[None]
    inter = own.astype(np.float32) @ own.T.astype(np.float32)
    size = np.maximum(own.sum(1), 1)
    overlap = inter / np.minimum(size[:, None], size[None, :])
    ok = (overlap[gi, aj] <= max_overlap) | (gi == aj)
    fit = np.where(ok, fit, np.inf)
    order = np.argsort(fit, kind="stable")[:max_pairs]
    order = order[np.isfinite(fit[order])]
    gi, aj, fit = gi[order], aj[order], fit[order]
    # the 5% rule, each SQ judged on its own seeded cloud
    Ps, Ms = pt.prepare_clouds([points[r] for r in regions], 200, seed=int(rng.integers(2**31)))
    alt = np.asarray(_all_orientation_scores(sqs, jnp.asarray(Ps), jnp.asarray(Ms), jax.random.split(k_or, M)))
    keep = alt <= tolerance * alt[:, :1]
    keep[:, 0] = True
    rows = [(g, a, o, f) for g, a, f in zip(gi, aj, fit) for o in np.flatnonzero(keep[a])]
    g_idx = np.array([r[0] for r in rows])
    a_idx = np.array([r[1] for r in rows])
    o_idx = np.array([r[2] for r in rows])
    fit_k = np.array([r[3] for r in rows])
    alts = jax.vmap(pt.alternative_orientations)(sqs)  # (M, 6)
    # the candidates' SQs gathered in NumPy: jnp indexing by these (K,) index arrays compiled 23
    # small programs for every new candidate count K, i.e. for every cloud (1.2-2.5 s a tool)
    grasp = jax.tree.map(lambda v: np.asarray(v)[g_idx], sqs)
    action = jax.tree.map(lambda v: np.asarray(v)[a_idx, o_idx], alts)
    vec, feat, rot, trans = candidate_features(grasp, action, mass)
    return CandidateSet(g_idx, a_idx, o_idx, fit_k, vec, feat, rot, trans, sqs, alts, np.asarray(fits.fit_score),
                        np.asarray(d), np.asarray(P))
