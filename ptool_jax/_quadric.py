"""Starts from an algebraic quadric fit (for partial views): superparaboloids, and boxes in
the quadric's eigenframe.

The fitter's starts align an SQ's axis with an axis of the cloud's PCA frame. A partial
view of a bowl (one side of it) has PCA axes unrelated to the bowl's, and LM from them
ends in a local minimum. A general quadric fitted to the points by linear least squares
follows the bowl's curvature whatever part of it is seen: for an elliptic paraboloid (a
superparaboloid with ``e1 = e2 = 1``) it is exact, and an eigenvector of its quadratic
form is the bowl's axis (the one of least curvature for a paraboloid; for the box-like
and pointed shapes of other exponents, one of the others may be closer, so each is tried).
The same eigenframe often follows a partial view of a closed shape more closely than its PCA
frame (on failed 60% views of tapered shapes of ``benchmarks/fit_accuracy.py``, the cosines of
the true axes with the nearest eigenvectors 0.97-0.99 where the PCA axes' were 0.68-0.88), so it
frames the tapered sub-fit's extra starts (:func:`box_starts`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["box_starts", "paraboloid_starts"]

#: Each eigenvector of the quadric as local z in turn (cyclic: the frames stay right-handed).
_CYCLIC = ([1, 2, 0], [2, 0, 1], [0, 1, 2])


def _quadric(q: jax.Array, w: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The unit-norm quadric ``x^T A x + b^T x + c = 0`` with the least algebraic residual
    over the points ``q`` ``(M, 3)`` with ``w > 0`` (``w`` ``(M,)``): ``(A (3, 3), b (3,), c ())``."""
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    D = jnp.stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, x, y, z, jnp.ones_like(x)], axis=1)
    ww = (w > 0).astype(q.dtype)
    _, V = jnp.linalg.eigh((D * ww[:, None]).T @ D)  # (10, 10); the least eigenvalue's vector
    c = V[:, 0]
    A = jnp.stack([jnp.stack([c[0], c[3], c[4]]), jnp.stack([c[3], c[1], c[5]]), jnp.stack([c[4], c[5], c[2]])])
    return A, c[6:9], c[9]


def _range(u: jax.Array, valid: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The least and greatest coordinates ``(3,)`` each of the valid rows of ``u`` ``(M, 3)``
    (``valid`` ``(M, 1)``)."""
    return jnp.min(jnp.where(valid, u, jnp.inf), axis=0), jnp.max(jnp.where(valid, u, -jnp.inf), axis=0)


def _axis_starts(u: jax.Array, valid: jax.Array, lam: jax.Array, E: jax.Array, bb: jax.Array,
                 c: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The two starts (opening along ``+E[:, 2]`` and ``-E[:, 2]``) for the quadric's
    eigen-coordinates ``u`` ``(M, 3)`` of the points, eigenvalues ``lam`` and linear terms
    ``bb`` in that frame; see :func:`paraboloid_starts`."""
    lo, hi = _range(u, valid)
    # the vertex: the lateral stationary point, then the quadric's zero along the axis
    safe = jnp.where(jnp.abs(lam[:2]) > 1e-6, lam[:2], 1e-6)
    lat = jnp.clip(-bb[:2] / (2.0 * safe), lo[:2] - 0.5, hi[:2] + 0.5)
    rest = c + jnp.sum(lam[:2] * lat * lat + bb[:2] * lat)
    axial = -rest / jnp.where(jnp.abs(bb[2]) > 1e-6, bb[2], 1e-6)

    def start(s):
        # the apex below all the points (seen from the opening side), at most a unit below
        ax = jnp.where(s > 0, jnp.clip(axial, lo[2] - 1.0, lo[2]), jnp.clip(axial, hi[2], hi[2] + 1.0))
        vertex = jnp.stack([lat[0], lat[1], ax])
        d = u - vertex
        height = jnp.max(jnp.where(valid[:, 0], s * d[:, 2], 0.0))
        half = jnp.max(jnp.where(valid, jnp.abs(d[:, :2]), 0.0), axis=0)
        a = jnp.clip(jnp.stack([half[0], half[1], height]), 0.02, 2.5)
        R0 = jnp.stack([E[:, 0], s * E[:, 1], s * E[:, 2]], axis=1)
        R0 = R0.at[:, 0].multiply(jnp.sign(jnp.linalg.det(R0)))
        return R0, E @ vertex, jnp.log(a)

    return jax.vmap(start)(jnp.array([1.0, -1.0], u.dtype))


def paraboloid_starts(q: jax.Array, w: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Six superparaboloid starts: along each eigenvector of the fitted quadric's quadratic
    form, opening either way, with the apex at the quadric's vertex.

    Args:
      q: ``(M, 3)`` points in the fitter's normalised frame (about unit size).
      w: ``(M,)`` weights; points with ``w > 0`` count.
    Returns:
      ``(R0 (6, 3, 3), t (6, 3), log_a (6, 3))``: start frames (columns: local x, y, z, with
      z the opening direction), apex positions and log scales (the points' lateral
      half-extents about the axis and their height above the apex).
    """
    b, c, lam, E = _eigenframe(q, w)
    u, bb, valid = q @ E, E.T @ b, (w > 0)[:, None]
    out = []
    for order in _CYCLIC:
        o = jnp.array(order)
        out.append(_axis_starts(u[:, o], valid, lam[o], E[:, o], bb[o], c))
    return jax.tree.map(lambda *v: jnp.concatenate(v), *out)


def box_starts(q: jax.Array, w: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Three boxes in the fitted quadric's eigenframe, each eigenvector as local z in turn:
    the points' bounding box in that frame (centre and half-extents, at least 0.02).

    Args:
      q: ``(M, 3)`` points in the fitter's normalised frame (about unit size).
      w: ``(M,)`` weights; points with ``w > 0`` count.
    Returns:
      ``(R0 (3, 3, 3), t (3, 3), log_a (3, 3))``: start frames (columns: local x, y, z;
      right-handed), box centres and log half-extents along local x, y, z.
    """
    E = _eigenframe(q, w)[3]
    E = E.at[:, 2].multiply(jnp.sign(jnp.linalg.det(E)))
    valid = (w > 0)[:, None]

    def start(o):
        R0 = E[:, o]
        u = q @ R0
        lo, hi = _range(u, valid)
        return R0, R0 @ (0.5 * (hi + lo)), jnp.log(jnp.maximum(0.5 * (hi - lo), 0.02))

    return jax.vmap(start)(jnp.array(_CYCLIC))


def _eigenframe(q: jax.Array, w: jax.Array):
    """The linear terms of the quadric of :func:`_quadric` and the eigen-decomposition of its
    quadratic form: ``(b (3,), c (), eigenvalues (3,) ascending, eigenvectors (3, 3) as columns)``."""
    A, b, c = _quadric(q, w)
    lam, E = jnp.linalg.eigh(A)
    return b, c, lam, E
