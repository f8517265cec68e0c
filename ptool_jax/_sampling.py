"""Close-to-uniform surface sampling of superquadrics, with exact normals, and meshing.

The surface is parametrised by ``(u, v)``: ``u`` in [0, 1) runs along the profile
(pole to pole for a superellipsoid, apex to rim for a superparaboloid) and ``v``
in [0, 1) around the z axis. Each superellipse is reached by radially projecting a
square's boundary onto it, which keeps the parametrisation's distortion bounded
for every exponent (a plain angle parametrisation squeezes the flat faces of a
box-like SQ into a sliver of parameter space). A dense grid of cells is weighted
by its true area (the parametric Jacobian, ``jax.jvp``) and samples are drawn by
stratified resampling over cells with jitter inside each cell; normals are the
normalised cross product of the parametric tangents of the deformed, posed
surface, so they are exact for tapered and bent SQs (they equal the normalised
gradient of the inside-outside function).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._deform import bend, taper
from ._superquadric import SUPERPARABOLOID, Superquadric

__all__ = [
    "SurfaceSample",
    "surface_point",
    "surface_point_and_normal",
    "sample_surface",
    "surface_grid",
    "surface_mesh",
]

_EPS = 1e-12
GRID_U, GRID_V = 48, 96  # resampling grid (cells along the profile and around z)


class SurfaceSample(NamedTuple):
    """Points on an SQ surface."""

    points: jax.Array  # (n, 3) float, metres, cloud frame
    normals: jax.Array  # (n, 3) float, unit, outward


def _spow(c: jax.Array, e: jax.Array) -> jax.Array:
    return jnp.sign(c) * jnp.exp(e * 0.5 * jnp.log(c * c + _EPS))


def _ball_project(a: jax.Array, b: jax.Array, e: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Radially project ``(a, b)`` onto the superellipse ``|x|^(2/e) + |y|^(2/e) = 1``."""
    p = 2.0 / e
    la = p * 0.5 * jnp.log(a * a + _EPS)
    lb = p * 0.5 * jnp.log(b * b + _EPS)
    norm = jnp.exp(jnp.logaddexp(la, lb) / p)
    return a / norm, b / norm


def _half_square(u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """u in [0, 1): path (0,-1) -> (1,-1) -> (1,1) -> (0,1) on the right half of the square."""
    t = 4.0 * u
    r = jnp.where(t < 1.0, t, jnp.where(t < 3.0, 1.0, 4.0 - t))
    z = jnp.where(t < 1.0, -1.0, jnp.where(t < 3.0, t - 2.0, 1.0))
    return r, z


def _square(v: jax.Array) -> tuple[jax.Array, jax.Array]:
    """v in [0, 1): counter-clockwise around the square [-1, 1]^2, starting at (1, -1)."""
    t = 8.0 * v
    x = jnp.select([t < 2.0, t < 4.0, t < 6.0], [1.0, 3.0 - t, -1.0], t - 7.0)
    y = jnp.select([t < 2.0, t < 4.0, t < 6.0], [t - 1.0, 1.0, 5.0 - t], -1.0)
    return x, y


def _paraboloid_profile(u: jax.Array, e1: jax.Array) -> tuple[jax.Array, jax.Array]:
    """u in [0, 1) -> (r, zeta) on ``zeta = r^(2/e1)``, spread along the curve.

    The first half walks r from 0 to the knee, the second zeta from the knee to 1,
    where the knee is the point of the curve nearest (1, 0); each part is a graph
    over its own variable, so both stay well conditioned for every e1.
    """
    p = 2.0 / e1
    # knee: r_k^p = zeta_k, chosen where the curve's slope is 1: p r^(p-1) = 1
    r_k = jnp.exp(jnp.log(1.0 / p) / (p - 1.0 + 1e-9))
    r_k = jnp.clip(jnp.where(p > 1.0 + 1e-6, r_k, 0.5), 0.05, 0.95)
    z_k = jnp.exp(p * jnp.log(r_k))
    s = 2.0 * u
    r1 = s * r_k
    z2 = z_k + (s - 1.0) * (1.0 - z_k)
    r = jnp.where(s < 1.0, r1, jnp.exp(jnp.log(jnp.maximum(z2, _EPS)) / p))
    z = jnp.where(s < 1.0, jnp.exp(p * 0.5 * jnp.log(r1 * r1 + _EPS)), z2)
    return r, z


def _canonical(sq: Superquadric, uv: jax.Array, variant: str | None = None) -> jax.Array:
    """Canonical undeformed surface point for parameters ``uv`` ``(2,)``."""
    a, (e1, e2) = sq.scale, (sq.shape[0], sq.shape[1])
    sx, sy = _square(uv[1])
    cx, cy = _ball_project(sx, sy, e2)
    if variant != "paraboloid":
        er, ez = _ball_project(*_half_square(uv[0]), e1)
    if variant in (None, "paraboloid"):
        pr, pz = _paraboloid_profile(uv[0], e1)
    if variant is None:
        par = sq.kind == SUPERPARABOLOID
        r, z = jnp.where(par, pr, er), jnp.where(par, pz, ez)
    else:
        r, z = (pr, pz) if variant == "paraboloid" else (er, ez)
    return jnp.stack([a[0] * r * cx, a[1] * r * cy, a[2] * z])


def _surface_point(sq: Superquadric, uv: jax.Array, variant: str | None = None) -> jax.Array:
    """:func:`surface_point`; a static ``variant`` (see :func:`_sample_points`) skips the
    profile and deformations the SQ does not have."""
    q = _canonical(sq, uv, variant)  # then the steps of from_canonical: taper, bend, pose
    if variant in (None, "tapered"):
        q = taper(q, sq.effective_taper, sq.scale[2])
    if variant in (None, "bent"):
        q = bend(q, sq.curvature)
    return sq.rotation @ q + sq.centre


def surface_point(sq: Superquadric, uv: jax.Array) -> jax.Array:
    """Cloud-frame surface point ``(3,)`` of ``sq`` at parameters ``uv`` in [0, 1)^2."""
    return _surface_point(sq, uv)


def surface_point_and_normal(sq: Superquadric, uv: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Point, unit outward normal and area density ``|dp/du x dp/dv|`` at ``uv``."""
    return _surface_point_and_normal(sq, uv)


def _surface_point_and_normal(sq: Superquadric, uv: jax.Array, variant: str | None = None
                              ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """:func:`surface_point_and_normal`; a static ``variant`` as in :func:`_surface_point`."""
    f = lambda t: _surface_point(sq, t, variant)  # noqa: E731
    p, du = jax.jvp(f, (uv,), (jnp.array([1.0, 0.0], uv.dtype),))
    _, dv = jax.jvp(f, (uv,), (jnp.array([0.0, 1.0], uv.dtype),))
    n = jnp.cross(dv, du)
    area = jnp.linalg.norm(n)
    return p, n / jnp.maximum(area, 1e-30), area


def _cell_centres(nu: int, nv: int, dtype) -> jax.Array:
    u = (jnp.arange(nu, dtype=dtype) + 0.5) / nu
    v = (jnp.arange(nv, dtype=dtype) + 0.5) / nv
    return jnp.stack(jnp.meshgrid(u, v, indexing="ij"), -1).reshape(-1, 2)


def _sample_uv(sq: Superquadric, key: jax.Array, n: int, grid: tuple[int, int], variant: str | None = None
               ) -> jax.Array:
    """``(n, 2)`` parameters of close-to-uniform surface samples: cells of a ``grid`` over
    ``uv`` drawn in proportion to their area (stratified), jittered within the cell."""
    return _sample_uv_area(sq, key, n, grid, variant)[0]


def _sample_uv_area(sq: Superquadric, key: jax.Array, n: int, grid: tuple[int, int], variant: str | None = None
                    ) -> tuple[jax.Array, jax.Array]:
    """:func:`_sample_uv` and the surface area ``()`` it measured on the grid (m^2)."""
    dtype = sq.scale.dtype
    nu, nv = grid
    centres = _cell_centres(nu, nv, dtype)
    # cell areas from the corner grid: half the cross product of the diagonals
    u = jnp.linspace(0.0, 1.0, nu + 1, dtype=dtype).at[0].set(1e-6).at[-1].set(1.0 - 1e-6)
    v = jnp.arange(nv + 1, dtype=dtype) / nv
    uv = jnp.stack(jnp.meshgrid(u, v, indexing="ij"), -1).reshape(-1, 2)
    c = jax.vmap(lambda t: _surface_point(sq, t, variant))(uv).reshape(nu + 1, nv + 1, 3)
    d1 = c[1:, 1:] - c[:-1, :-1]
    d2 = c[:-1, 1:] - c[1:, :-1]
    area = 0.5 * jnp.linalg.norm(jnp.cross(d1, d2), axis=-1).reshape(-1)
    cdf = jnp.cumsum(area)
    cdf = cdf / cdf[-1]
    k1, k2 = jax.random.split(key)
    targets = (jnp.arange(n, dtype=dtype) + jax.random.uniform(k1, (n,), dtype)) / n
    cell = jnp.clip(jnp.searchsorted(cdf, targets), 0, nu * nv - 1)
    jitter = jax.random.uniform(k2, (n, 2), dtype) - 0.5
    uv = centres[cell] + jitter * jnp.array([1.0 / nu, 1.0 / nv], dtype)
    return jnp.stack([jnp.clip(uv[:, 0], 1e-6, 1.0 - 1e-6), jnp.mod(uv[:, 1], 1.0)], -1), jnp.sum(area)


def _sample_surface(sq: Superquadric, key: jax.Array, n: int = 1000, grid: tuple[int, int] = (GRID_U, GRID_V)
                    ) -> SurfaceSample:
    """``n`` close-to-uniform samples of one SQ's surface, with exact outward normals.

    Superparaboloids are sampled on their curved surface only (the open rim is
    not capped), which is what a scanned bowl or spoon head looks like.
    ``n`` and ``grid`` (the resampling grid, cells along the profile and around z; its
    cost dominates for small ``n``: a coarser grid is a cheaper, less uniform sample) are
    static. Batch over SQs with ``jax.vmap(sample_surface, (0, 0, None))``.
    """
    pts, nrm, _ = jax.vmap(surface_point_and_normal, (None, 0))(sq, _sample_uv(sq, key, n, grid))
    return SurfaceSample(pts, nrm)


def _sample_points(sq: Superquadric, key: jax.Array, n: int, grid: tuple[int, int], variant: str) -> jax.Array:
    """The points ``(n, 3)`` of :func:`sample_surface` (the same ones, up to rounding) for an
    SQ known to be ``variant`` (static: ``"plain"``, ``"tapered"``, ``"bent"`` or
    ``"paraboloid"``, i.e. one of the sub-fits of fitting), skipping the profile and
    deformations it does not have, for fit scores: 0.2-0.7 of the time (measured;
    plain and paraboloid the least)."""
    return jax.vmap(lambda t: _surface_point(sq, t, variant))(_sample_uv(sq, key, n, grid, variant))


def _sample_points_normals(sq: Superquadric, key: jax.Array, n: int, grid: tuple[int, int], variant: str
                           ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """:func:`_sample_points` with the unit normals ``(n, 3)`` at the samples and the
    surface area ``()`` (m^2) of the sampled SQ."""
    uv, area = _sample_uv_area(sq, key, n, grid, variant)
    pts, nrm, _ = jax.vmap(lambda t: _surface_point_and_normal(sq, t, variant))(uv)
    return pts, nrm, area


sample_surface = jax.jit(_sample_surface, static_argnames=("n", "grid"))
sample_surface.__doc__ = _sample_surface.__doc__


@partial(jax.jit, static_argnames=("nu", "nv"))
def surface_grid(sq: Superquadric, nu: int = 32, nv: int = 64) -> SurfaceSample:
    """Points and normals on a regular ``(nu + 1) x nv`` parameter grid (rows: profile)."""
    u = jnp.linspace(0.0, 1.0, nu + 1)
    v = jnp.arange(nv) / nv
    uv = jnp.stack(jnp.meshgrid(u, v, indexing="ij"), -1).reshape(-1, 2).astype(sq.scale.dtype)
    pts, nrm, _ = jax.vmap(surface_point_and_normal, (None, 0))(sq, uv)
    return SurfaceSample(pts, nrm)


def surface_mesh(sq: Superquadric, nu: int = 32, nv: int = 64):
    """Triangle mesh of one SQ: ``(vertices (V, 3) m, faces (F, 3) int, normals (V, 3))``.

    Returns numpy arrays (host side); faces are wound counter-clockwise seen from
    outside. A superellipsoid is closed (each pole is one vertex with a triangle fan),
    a superparaboloid is closed at its apex and open at the rim.
    """
    import numpy as np

    grid = surface_grid(sq, nu, nv)
    verts = np.asarray(grid.points).reshape(nu + 1, nv, 3)
    nrms = np.asarray(grid.normals).reshape(nu + 1, nv, 3)
    closed_top = int(sq.kind) != SUPERPARABOLOID
    rows = list(range(1, nu)) + ([] if closed_top else [nu])  # ring rows kept as rings
    ring_v = verts[rows].reshape(-1, 3)
    ring_n = nrms[rows].reshape(-1, 3)

    def pole(r_pole, r_next):
        n = nrms[r_next].mean(0)
        return verts[r_pole].mean(0), n / max(np.linalg.norm(n), 1e-30)

    bottom_v, bottom_n = pole(0, 1)
    vs, ns = [bottom_v[None], ring_v], [bottom_n[None], ring_n]
    if closed_top:
        top_v, top_n = pole(nu, nu - 1)
        vs.append(top_v[None])
        ns.append(top_n[None])
    V = np.concatenate(vs)
    N = np.concatenate(ns)
    n_rings = len(rows)
    ring = lambda i, j: 1 + i * nv + (j % nv)  # noqa: E731
    j = np.arange(nv)
    # a = (i, j), b = (i, j+1), c = (i+1, j+1), d = (i+1, j); the list below is wound clockwise
    # seen from outside and reversed at the end (tests check the signed volume is positive)
    faces = [np.stack([np.zeros(nv, int), ring(0, j + 1), ring(0, j)], -1)]  # bottom fan
    for i in range(n_rings - 1):
        a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)
        faces += [np.stack([a, d, c], -1), np.stack([a, c, b], -1)]
    if closed_top:
        top = len(V) - 1
        faces.append(np.stack([np.full(nv, top), ring(n_rings - 1, j), ring(n_rings - 1, j + 1)], -1))
    return V, np.ascontiguousarray(np.concatenate(faces)[:, ::-1]).astype(np.int64), N
