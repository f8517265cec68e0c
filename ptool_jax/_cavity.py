"""Which side of a fitted surface the material is on, from the cloud's outward normals.

A superparaboloid fitted to a bowl and one fitted to the rounded end of a solid (a bottle's
shoulder, a rolling pin's end) can have the same parameters: the SQ alone does not say on
which side of its surface the object is. The cloud's outward normals do. Each point's normal
is compared with the fitted surface's outward normal (the gradient of the inside-outside
function ``F`` at the point): on the convex cap of a solid they agree everywhere; on a
bowl's inner wall they are opposite (the wall's outward normals face the cavity); a fit to
both walls of a thin bowl has about half of each. The *cavity fraction* is the fraction
of opposite ones.

Measured on the 59 superparaboloid fits among the segments of ptool's extraction of the
ToolWeb meshes (face normals, 2026-12-24): bowls, ladles, mugs, spoon and tablespoon heads,
frying pans and plates 0.23-1.0 (median 0.48), and a pencil's tip (a cap, missed) 0.21;
bottles, rolling-pin ends, knives, chopsticks and the ends of spoon handles 0.0-0.11; none
in between. :data:`CAP_BELOW` = 0.15.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._superquadric import SUPERPARABOLOID, Superquadric, inside_outside

__all__ = ["CAP_BELOW", "CAVITY_POINTS", "cavity_fraction", "cavity_fractions", "is_cap"]

#: A superparaboloid whose cavity fraction is below this is the closed cap of a solid.
CAP_BELOW = 0.15
#: Points per cloud that :func:`cavity_fractions` uses (a fixed-size random subset, so one
#: compilation serves every batch of the same size).
CAVITY_POINTS = 512

_gradients = jax.vmap(jax.grad(inside_outside, argnums=1), (None, 0))


def cavity_fraction(sq: Superquadric, points: jax.Array, normals: jax.Array,
                    mask: jax.Array | None = None) -> jax.Array:
    """The fraction of the points whose outward normal faces against ``sq``'s outward normal.

    Args:
      sq: one SQ (cloud frame), fitted to ``points``.
      points: ``(n, 3)`` m, cloud frame.
      normals: ``(n, 3)`` the object's outward normals at ``points``; zero rows = unknown.
      mask: ``(n,)`` bool, the points to count (default all).
    Returns:
      ``()`` in [0, 1]; NaN when no counted point has a normal.
    """
    points, normals = jnp.asarray(points), jnp.asarray(normals, points.dtype)
    valid = jnp.ones(points.shape[0], bool) if mask is None else jnp.asarray(mask, bool)
    dot = jnp.sum(_gradients(sq, points) * normals, axis=-1)
    valid = valid & (jnp.sum(normals * normals, axis=-1) > 0.25) & jnp.isfinite(dot)
    n = jnp.sum(valid)
    return jnp.where(n > 0, jnp.sum(valid & (dot < 0)) / jnp.maximum(n, 1), jnp.nan)


@jax.jit
def _fractions(sqs: Superquadric, points: jax.Array, normals: jax.Array, mask: jax.Array) -> jax.Array:
    return jax.vmap(cavity_fraction)(sqs, points, normals, mask)


def cavity_fractions(sqs: Superquadric, clouds, normals, seed: int = 0) -> np.ndarray:
    """:func:`cavity_fraction` of ``M`` SQs, each against its own cloud, in one compiled call.

    Args:
      sqs: ``(M,)`` batched SQs, cloud frame.
      clouds, normals: ``M`` arrays ``(n_i, 3)`` each (points in m, outward normals, zero
        rows unknown). Each cloud is reduced to :data:`CAVITY_POINTS` points drawn at random
        (with replacement when it has fewer), seeded by ``seed``.
    Returns:
      ``(M,)`` float64; NaN where a cloud has no normals.
    """
    m = len(clouds)
    if len(normals) != m or int(np.shape(sqs.kind)[0]) != m:
        raise ValueError(f"need one cloud and one normals array per SQ, got {int(np.shape(sqs.kind)[0])} SQs, "
                         f"{m} clouds and {len(normals)} normals")
    if m == 0:
        return np.zeros(0)
    rng = np.random.default_rng(seed)
    P = np.zeros((m, CAVITY_POINTS, 3))
    N = np.zeros((m, CAVITY_POINTS, 3))
    W = np.zeros((m, CAVITY_POINTS), bool)
    for i, (p, n) in enumerate(zip(clouds, normals)):
        p, n = np.asarray(p, np.float64), np.asarray(n, np.float64)
        if p.shape != n.shape or p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"cloud {i}: points {p.shape} and normals {n.shape} must both be (n, 3)")
        if len(p) == 0:
            continue
        j = rng.choice(len(p), CAVITY_POINTS, replace=len(p) < CAVITY_POINTS)
        P[i], N[i], W[i] = p[j], n[j], True
    return np.asarray(_fractions(sqs, jnp.asarray(P), jnp.asarray(N), jnp.asarray(W)), np.float64)


def is_cap(kind, fraction) -> np.ndarray:
    """``(M,)`` bool: superparaboloids whose cavity fraction says they are the closed cap of a
    solid (below :data:`CAP_BELOW`); False where the fraction is unknown (NaN)."""
    kind, fraction = np.asarray(kind), np.asarray(fraction, np.float64)
    return (kind == SUPERPARABOLOID) & (np.nan_to_num(fraction, nan=1.0) < CAP_BELOW)
