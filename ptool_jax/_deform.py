"""Tapering and bending of a superquadric, in its local frame, with exact inverses.

Forward maps take a point of the undeformed canonical SQ to the deformed SQ (both
in the SQ's local frame, before the rigid pose); inverse maps undo them. The
order is: canonical -> :func:`taper` -> :func:`bend` -> rigid pose, so an
inside-outside query applies :func:`unbend` then :func:`untaper`.

Tapering (Jaklic et al. 2000): ``x' = (Kx z / a3 + 1) x``, ``y' = (Ky z / a3 + 1) y``.
Bending: the local z axis is bent onto a circle of curvature ``kappa`` (1/m,
radius ``1/kappa``) in the local x-z plane, centred at ``(1/kappa, 0, 0)``;
``kappa > 0`` bends towards +x, ``kappa = 0`` is no bending. Every formula is
written so it is smooth (and differentiable) through ``kappa = 0``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["taper", "untaper", "bend", "unbend", "MIN_TAPER_FACTOR"]

#: Tapering factors ``K z / a3 + 1`` are clamped to at least this in :func:`untaper`,
#: so points far outside the SQ never divide by zero.
MIN_TAPER_FACTOR = 1e-3


def taper(p: jax.Array, taper_xy: jax.Array, a3: jax.Array) -> jax.Array:
    """Forward tapering of a local point ``p`` ``(3,)``; ``taper_xy = (Kx, Ky)`` in [-1, 1]."""
    fz = p[2] / a3
    return jnp.stack([p[0] * (taper_xy[0] * fz + 1.0), p[1] * (taper_xy[1] * fz + 1.0), p[2]])


def untaper(p: jax.Array, taper_xy: jax.Array, a3: jax.Array) -> jax.Array:
    """Inverse of :func:`taper` (divides by the tapering factor)."""
    fz = p[2] / a3
    fx = jnp.maximum(taper_xy[0] * fz + 1.0, MIN_TAPER_FACTOR)
    fy = jnp.maximum(taper_xy[1] * fz + 1.0, MIN_TAPER_FACTOR)
    return jnp.stack([p[0] / fx, p[1] / fy, p[2]])


def bend(p: jax.Array, kappa: jax.Array) -> jax.Array:
    """Forward circular bending of local point ``p`` ``(3,)`` with curvature ``kappa`` (1/m).

    The point at height ``z`` on the axis goes to the arc point at angle
    ``kappa z``; its x offset becomes a radial offset, so arc length along the axis
    is preserved.
    """
    x, y, z = p[0], p[1], p[2]
    th = kappa * z
    # (1 - cos th) / kappa = z sin(th/2) sinc(th/2);  sin(th) / kappa = z sinc(th)
    one_minus_cos_over_k = z * jnp.sin(0.5 * th) * jnp.sinc(0.5 * th / jnp.pi)
    sin_over_k = z * jnp.sinc(th / jnp.pi)
    X = x * jnp.cos(th) + one_minus_cos_over_k
    Z = sin_over_k - x * jnp.sin(th)
    return jnp.stack([X, y, Z])


def unbend(p: jax.Array, kappa: jax.Array) -> jax.Array:
    """Inverse of :func:`bend`, exact for points nearer the axis than the bending centre."""
    X, Y, Z = p[0], p[1], p[2]
    u = 1.0 - kappa * X  # = kappa * (distance to the bending centre), > 0 for valid points
    v = kappa * Z
    s = jnp.sqrt(u * u + v * v)
    # x = (1 - s) / kappa, rewritten without cancellation: (2X - kappa (X^2 + Z^2)) / (1 + s)
    x = (2.0 * X - kappa * (X * X + Z * Z)) / (1.0 + s)
    # z = atan2(v, u) / kappa, with the kappa -> 0 limit Z / u handled by a double where
    tiny = jnp.abs(kappa) < 1e-12
    k_safe = jnp.where(tiny, 1.0, kappa)
    z_gen = jnp.arctan2(jnp.where(tiny, 0.0, v), u) / k_safe
    z = jnp.where(tiny, Z / u, z_gen)
    return jnp.stack([x, Y, z])
