"""Nearest-neighbour reductions between two point sets, in cache-sized blocks.

The fit scores need, for a cloud ``P`` ``(N, 3)`` and a surface sample ``S`` ``(K, 3)``,
each point's nearest sample and each sample's nearest (valid) point. Taking both from one
``(N, K)`` squared-distance matrix reads and writes 4 MB per pair at N = K = 1000 in
float32, several passes of it, at memory speed. :func:`nearest` computes the matrix
``BLOCK`` samples at a time (a block fits the L2 cache) and reduces each block while it is
there (7.1 -> 4.1 ms per cloud for the four sub-fit scores of a fit, measured 2026-12-17, one
core). Each block is ``(BLOCK, N)``, samples along the rows, and its squared distances are
summed coordinate by coordinate, ``sum_c (s_c - p_c)^2``, instead of ``|p|^2 + |s|^2 - 2 p.s``
from a matrix product of inner size 3: XLA fuses the elementwise form into the reductions,
and a sample's minimum runs along the contiguous points. Measured 2026-12-22 on one core,
blocks of 16 clouds, old and new interleaved in one process: the outlier filter 0.60 -> 0.33
ms per cloud, the solver (its coarse stage's scores) 5.1 -> 4.6 ms, the four sub-fit scores
unchanged (2.3 ms); ``fit_superquadrics`` at batch 200 on 2 cores 190 -> 226 fits/s. The
values are the exact squared distances rounded once per term, without the cancellation of
the product form (whose error grows with ``|p|^2``).
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp

from ._carry import tie

__all__ = ["FAR", "FAR_POINT", "BLOCK", "pairwise_sq", "nearest"]

#: Squared distance added to masked entries so a min ignores them (float32-safe, >> any real one).
FAR = 1e30
#: A coordinate (m) for points that must never be anyone's nearest: its squared distances
#: (~3e30) stay finite in float32.
FAR_POINT = 1e15
#: Samples per block: 100 x 1000 float32 distances are 0.4 MB (100, 200 and 250 measured alike;
#: 100 divides the 300 samples of the coarse stage's scores as well).
BLOCK = 100


def pairwise_sq(P: jax.Array, S: jax.Array) -> jax.Array:
    """``(N, K)`` squared distances between the rows of ``P`` and ``S`` (one matrix product)."""
    return jnp.maximum(jnp.sum(P * P, 1)[:, None] + jnp.sum(S * S, 1)[None, :] - 2.0 * P @ S.T, 0.0)


def nearest(P: jax.Array, S: jax.Array, col_masks: Sequence[jax.Array] = (), *, argmin: bool = False,
            exclude_self: bool = False) -> tuple[jax.Array, jax.Array | None, list[jax.Array]]:
    """Minima of the squared distances between ``P`` and ``S`` both ways, block by block.

    Args:
      P: ``(N, 3)`` points; S: ``(K, 3)`` samples (same units).
      col_masks: ``(N,)`` masks of ``P``; for each, every sample's squared distance to
        its nearest point with mask ``> 0`` (:data:`FAR` or more if there is none).
      argmin: also return each point's nearest sample's index (the first on ties).
      exclude_self: ``S`` is ``P`` (``K == N``) and a point is not its own neighbour.
    Returns:
      ``(row_min (N,), row_argmin (N,) int32 or None, [col_min (K,) per mask])``: squared
      distances, units of ``P`` squared.
    """
    N, K = P.shape[0], S.shape[0]
    bs = min(BLOCK, K)
    nb = -(-K // bs)
    pad = nb * bs - K
    # padding samples far away: never a point's nearest, their minima dropped
    Sp = jnp.concatenate([S, jnp.full((pad, S.shape[1]), FAR_POINT, S.dtype)]) if pad else S
    PT = P.T  # (3, N): a block's rows run along the points
    # additive masks (not a broadcast where, which XLA CPU materialises: 3x slower, measured)
    adds = [jnp.where(w > 0, 0.0, FAR).astype(P.dtype)[None, :] for w in col_masks]
    points = jnp.arange(N)

    # without sample minima, argmin or padding, a block's own points are the (bs, bs) square at
    # columns k0: only their minima need the self entries masked (the full block's mask took half
    # the time of the outlier filter, measured)
    own_square = exclude_self and not col_masks and not pad and not argmin
    eye = jnp.where(jnp.eye(bs, dtype=bool), FAR, 0.0).astype(P.dtype) if own_square else None

    def block(carry, a):
        Sk, k0 = a  # (bs, 3) samples k0 ... k0 + bs - 1
        d2 = sum((Sk[:, c:c + 1] - PT[c][None, :]) ** 2 for c in range(PT.shape[0]))  # (bs, N)
        if exclude_self and not own_square:
            d2 = d2 + jnp.where(k0 + jnp.arange(bs)[:, None] == points[None, :], FAR, 0.0).astype(d2.dtype)
        best, idx = carry
        m = jnp.min(d2, axis=0)
        if own_square:
            own = jnp.min(jax.lax.dynamic_slice_in_dim(d2, k0, bs, axis=1) + eye, axis=0)
            m = jax.lax.dynamic_update_slice_in_dim(m, own, k0, axis=0)
        if argmin:
            # the first row holding the block's minimum (jnp.argmin's choice on ties) as a plain
            # min-reduction: XLA CPU's variadic argmin reduce took 2.0-2.5 ms per 1000 x 1000 pair
            # against 1.0 ms for this (blocks of 16 clouds, one process, 2026-12-24; equal indices)
            rows = jax.lax.broadcasted_iota(jnp.int32, d2.shape, 0)
            j = jnp.min(jnp.where(d2 == m[None, :], rows, bs), axis=0) + k0
            idx = jnp.where(m < best, j, idx)
        cols = tuple(jnp.min(d2 + a, axis=1) for a in adds)
        return (jnp.minimum(best, m), idx), cols

    init = tie((jnp.full((N,), jnp.inf, P.dtype), jnp.zeros((N,), jnp.int32)), P[0, 0])  # batched from the start (._carry)
    (best, idx), cols = jax.lax.scan(block, init, (Sp.reshape(nb, bs, -1), jnp.arange(nb, dtype=jnp.int32) * bs))
    return best, (idx if argmin else None), [c.reshape(-1)[:K] for c in cols]
