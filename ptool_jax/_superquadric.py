"""The superquadric (SQ) pytree and its inside-outside function.

One SQ is one part of a tool. Fields are arrays, so a batch of SQs is the same
pytree with a leading batch axis (build with :func:`stack`, map with ``jax.vmap``).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ._deform import bend, taper, unbend, untaper
from ._rotation import euler_zyz_to_matrix

__all__ = [
    "SUPERELLIPSOID",
    "SUPERPARABOLOID",
    "Superquadric",
    "inside_outside",
    "inside_outside_canonical",
    "to_local",
    "to_canonical",
    "from_canonical",
    "stack",
    "unstack",
]

#: ``kind`` codes. (The p-tool vector stores ``t = -kind``: -1 superparaboloid, 0 superellipsoid.)
SUPERELLIPSOID = 0
SUPERPARABOLOID = 1

_EPS = 1e-30  # keeps powers of |x| differentiable at x = 0 (tiny: see _pow_abs)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Superquadric:
    """A superellipsoid or superparaboloid in general pose, optionally tapered and bent.

    Attributes (shapes for one SQ; a batch adds leading axes):
      scale: ``(3,)`` half-sizes ``a1 a2 a3`` in metres (for a superparaboloid ``a3``
        is the height from apex to rim).
      shape: ``(2,)`` exponents ``e1 e2`` in [0.1, 2] (e1 along z, e2 in the x-y section).
      euler_zyz: ``(3,)`` ZYZ Euler angles ``phi theta psi`` (rad), ``R = Rz Ry Rz``.
      centre: ``(3,)`` position of the local origin in the cloud frame (m); the
        centre of a superellipsoid, the apex of a superparaboloid.
      taper: ``(2,)`` tapering ``Kx Ky`` in [-1, 1] (superellipsoids only).
      bend: ``()`` bending radius ``k`` in metres, 0 = not bent (the paper's and the
        reference p-tools' convention); negative bends towards -x.
      kind: ``()`` int, :data:`SUPERELLIPSOID` or :data:`SUPERPARABOLOID`.
    """

    scale: jax.Array
    shape: jax.Array
    euler_zyz: jax.Array
    centre: jax.Array
    taper: jax.Array
    bend: jax.Array
    kind: jax.Array

    @staticmethod
    def create(
        scale,
        shape=(1.0, 1.0),
        euler_zyz=(0.0, 0.0, 0.0),
        centre=(0.0, 0.0, 0.0),
        taper=(0.0, 0.0),
        bend=0.0,
        kind=SUPERELLIPSOID,
    ) -> "Superquadric":
        """Build one SQ from array-likes, validating shapes and ranges on the host."""
        f = lambda v, n, name: _checked(v, n, name)  # noqa: E731
        sq = Superquadric(
            scale=f(scale, 3, "scale"),
            shape=f(shape, 2, "shape"),
            euler_zyz=f(euler_zyz, 3, "euler_zyz"),
            centre=f(centre, 3, "centre"),
            taper=f(taper, 2, "taper"),
            bend=jnp.asarray(bend, dtype=jnp.float64).reshape(()),
            kind=jnp.asarray(kind, dtype=jnp.int32).reshape(()),
        )
        if np.any(np.asarray(sq.scale) <= 0):
            raise ValueError(f"scale must be positive (metres), got {np.asarray(sq.scale)}")
        sh = np.asarray(sq.shape)
        if np.any(sh < 0.05) or np.any(sh > 2.5):
            raise ValueError(f"shape exponents e1, e2 must lie in about [0.1, 2], got {sh}")
        if np.any(np.abs(np.asarray(sq.taper)) > 1.0):
            raise ValueError(f"taper Kx, Ky must lie in [-1, 1], got {np.asarray(sq.taper)}")
        if int(sq.kind) not in (SUPERELLIPSOID, SUPERPARABOLOID):
            raise ValueError(f"kind must be 0 (superellipsoid) or 1 (superparaboloid), got {int(sq.kind)}")
        return sq

    @property
    def rotation(self) -> jax.Array:
        """``(3, 3)`` local-to-cloud rotation ``Rz(phi) Ry(theta) Rz(psi)``."""
        return euler_zyz_to_matrix(self.euler_zyz)

    @property
    def curvature(self) -> jax.Array:
        """Bending curvature ``1 / bend`` (1/m), 0 when not bent or a superparaboloid."""
        zero = (self.bend == 0) | (self.kind == SUPERPARABOLOID)
        return jnp.where(zero, 0.0, 1.0 / jnp.where(zero, 1.0, self.bend))

    @property
    def effective_taper(self) -> jax.Array:
        """``(2,)`` tapering actually applied (0 for a superparaboloid)."""
        return jnp.where(self.kind == SUPERPARABOLOID, 0.0, self.taper)

    def replace(self, **kw) -> "Superquadric":
        """A copy with some fields replaced."""
        return dataclasses.replace(self, **kw)


# programs that return SQs can be stored by jax.export (ptool_jax._aot); no auxiliary data
jax.export.register_pytree_node_serialization(
    Superquadric, serialized_name="ptool_jax.Superquadric",
    serialize_auxdata=lambda aux: b"", deserialize_auxdata=lambda data: ())


def _checked(v, n: int, name: str) -> jax.Array:
    a = jnp.asarray(v, dtype=jnp.float64)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not bool(jnp.all(jnp.isfinite(a))):
        raise ValueError(f"{name} must be finite, got {np.asarray(a)}")
    return a


def _pow_abs(x: jax.Array, p: jax.Array) -> jax.Array:
    """``|x| ** p`` for ``p > 0``, differentiable everywhere (x = 0 included)."""
    return jnp.exp(0.5 * p * jnp.log(x * x + _EPS))


def _section_term(tx: jax.Array, ty: jax.Array, e1: jax.Array, e2: jax.Array):
    """The cross-section term ``g = (|tx|^(2/e2) + |ty|^(2/e2))^(e2/e1)`` of ``F`` (``tx = x/a1``,
    ``ty = y/a2``) and its parts ``u = |tx|^(2/e2)``, ``v``, ``pos = u + v > 0``, ``u + v``
    (1 where not ``pos``)."""
    u, v = _pow_abs(tx, 2.0 / e2), _pow_abs(ty, 2.0 / e2)
    xy = u + v
    # double where: exact 0 on the z axis (an epsilon under this power, whose exponent
    # e2/e1 can be ~0.05, would lift F there by eps^(e2/e1))
    pos = xy > 0
    xy_safe = jnp.where(pos, xy, 1.0)
    return u, v, pos, xy_safe, jnp.where(pos, jnp.exp((e2 / e1) * jnp.log(xy_safe)), 0.0)


def inside_outside_canonical(q: jax.Array, scale: jax.Array, shape: jax.Array, kind: jax.Array) -> jax.Array:
    """Inside-outside ``F`` of an undeformed SQ at canonical-frame point ``q`` ``(3,)``.

    Superellipsoid: ``((x/a1)^(2/e2) + (y/a2)^(2/e2))^(e2/e1) + (z/a3)^(2/e1)``;
    ``F < 1`` inside, ``1`` on the surface. Superparaboloid:
    ``((x/a1)^(2/e2) + (y/a2)^(2/e2))^(e2/e1) - z/a3``; ``F < 0`` inside, 0 on the
    surface (apex at the origin, rim at ``z = a3``).
    """
    a1, a2, a3 = scale[0], scale[1], scale[2]
    e1, e2 = shape[0], shape[1]
    g = _section_term(q[0] / a1, q[1] / a2, e1, e2)[-1]
    f_ell = g + _pow_abs(q[2] / a3, 2.0 / e1)
    f_par = g - q[2] / a3
    return jnp.where(kind == SUPERPARABOLOID, f_par, f_ell)


def paraboloid_value_and_grad(q: jax.Array, scale: jax.Array, shape: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Superparaboloid ``F`` of :func:`inside_outside_canonical` at ``q`` ``(3,)`` and its
    gradient ``dF/dq`` ``(3,)`` in closed form (equal to ``jax.grad`` of it, at the cost of
    one evaluation: differentiating a Sampson distance ``F / |grad F|`` then needs first
    derivatives only). Also elementwise on coordinate-major points ``q`` ``(3, M)``:
    ``F`` ``(M,)``, gradients ``(3, M)``."""
    a1, a2, a3 = scale[0], scale[1], scale[2]
    e1, e2 = shape[0], shape[1]
    tx, ty = q[0] / a1, q[1] / a2
    u, v, pos, xy_safe, g = _section_term(tx, ty, e1, e2)
    # d g / d x = (e2/e1) g/xy * (2/e2) u tx / ((tx^2 + eps) a1), likewise y
    c = jnp.where(pos, (2.0 / e1) * g / xy_safe, 0.0)
    gx, gy = c * u * tx / ((tx * tx + _EPS) * a1), c * v * ty / ((ty * ty + _EPS) * a2)
    grad = jnp.stack([gx, gy, jnp.broadcast_to(-1.0 / a3, gx.shape)])
    return g - q[2] / a3, grad


def to_local(sq: Superquadric, x: jax.Array) -> jax.Array:
    """Cloud-frame point ``x`` ``(3,)`` -> the SQ's local (deformed) frame."""
    return sq.rotation.T @ (x - sq.centre)


def to_canonical(sq: Superquadric, x: jax.Array) -> jax.Array:
    """Cloud-frame point -> canonical (undeformed) frame: unpose, unbend, untaper."""
    p = to_local(sq, x)
    p = unbend(p, sq.curvature)
    return untaper(p, sq.effective_taper, sq.scale[2])


def from_canonical(sq: Superquadric, q: jax.Array) -> jax.Array:
    """Canonical-frame point -> cloud frame: taper, bend, pose (inverse of :func:`to_canonical`)."""
    p = taper(q, sq.effective_taper, sq.scale[2])
    p = bend(p, sq.curvature)
    return sq.rotation @ p + sq.centre


def inside_outside(sq: Superquadric, x: jax.Array) -> jax.Array:
    """Inside-outside function of ``sq`` at a cloud-frame point ``x`` ``(3,)`` (m).

    For clouds use ``jax.vmap(inside_outside, (None, 0))(sq, points)``.
    """
    return inside_outside_canonical(to_canonical(sq, x), sq.scale, sq.shape, sq.kind)


def stack(sqs: Sequence[Superquadric]) -> Superquadric:
    """Stack SQs into one batched pytree with a leading axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *sqs)


def unstack(sqs: Superquadric) -> list[Superquadric]:
    """Split a batched SQ pytree (leading axis) into a list of single SQs."""
    n = sqs.scale.shape[0]
    return [jax.tree.map(lambda v: v[i], sqs) for i in range(n)]
