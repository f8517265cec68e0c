"""Rotations: ZYZ Euler angles (the paper's convention), rotation vectors, frames.

All angles are radians. ``R = Rz(phi) @ Ry(theta) @ Rz(psi)``: a point in the SQ's
local frame ``x_local`` maps to the cloud frame as ``R @ x_local + centre``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = [
    "rot_x",
    "rot_y",
    "rot_z",
    "euler_zyz_to_matrix",
    "matrix_to_euler_zyz",
    "rotvec_to_matrix",
]


def rot_x(a: jax.Array) -> jax.Array:
    """Rotation by ``a`` rad about x, ``(3, 3)``."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rot_y(a: jax.Array) -> jax.Array:
    """Rotation by ``a`` rad about y, ``(3, 3)``."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rot_z(a: jax.Array) -> jax.Array:
    """Rotation by ``a`` rad about z, ``(3, 3)``."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def euler_zyz_to_matrix(euler_zyz_rad: jax.Array) -> jax.Array:
    """``(3,)`` ZYZ angles ``(phi, theta, psi)`` -> ``(3, 3)`` ``Rz(phi) Ry(theta) Rz(psi)``."""
    phi, theta, psi = euler_zyz_rad[0], euler_zyz_rad[1], euler_zyz_rad[2]
    return rot_z(phi) @ rot_y(theta) @ rot_z(psi)


def matrix_to_euler_zyz(R: jax.Array) -> jax.Array:
    """``(3, 3)`` rotation -> ``(3,)`` ZYZ angles with ``theta`` in ``[0, pi]``.

    At the gimbal poles (``theta`` = 0 or pi) ``psi`` is set to 0 and the whole
    rotation about z goes into ``phi``; the round trip through
    :func:`euler_zyz_to_matrix` is exact everywhere.
    """
    c = jnp.clip(R[2, 2], -1.0, 1.0)
    s = jnp.sqrt(R[0, 2] ** 2 + R[1, 2] ** 2)
    theta = jnp.arctan2(s, c)
    pole = s < 1e-9
    phi_gen = jnp.arctan2(R[1, 2], R[0, 2])
    psi_gen = jnp.arctan2(R[2, 1], -R[2, 0])
    # theta ~ 0: R = Rz(phi + psi); theta ~ pi: R = Rz(phi - psi) diag(-1, 1, -1).
    phi_pole = jnp.where(c > 0, jnp.arctan2(R[1, 0], R[0, 0]), jnp.arctan2(-R[1, 0], -R[0, 0]))
    phi = jnp.where(pole, phi_pole, phi_gen)
    psi = jnp.where(pole, 0.0, psi_gen)
    return jnp.stack([phi, theta, psi])


def rotvec_to_matrix(w: jax.Array) -> jax.Array:
    """Rotation vector ``(3,)`` (axis * angle, rad) -> ``(3, 3)`` (Rodrigues), smooth at 0."""
    th2 = jnp.sum(w * w)
    small = th2 < 1e-12
    th2_safe = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(th2_safe)
    a = jnp.where(small, 1.0 - th2 / 6.0, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / th2_safe)
    K = jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]], dtype=w.dtype)
    return jnp.eye(3, dtype=w.dtype) + a * K + b * (K @ K)
