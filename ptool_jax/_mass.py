"""Volume, centre of mass and inertia of superquadrics and of two-part tools.

Everything here is for ONE SQ (or one tool) and is pure, jit-able and
differentiable; batch with ``jax.vmap``. Masses are kg, lengths m, inertia
kg m^2. Results are in the frame the SQ is expressed in (its "cloud" frame):
the centre of mass is ``R @ com_local + centre`` and the inertia tensor, taken
about the centre of mass, is ``R @ I_local @ R.T``.

Method (the local-frame moments ``int 1, int p, int p p^T`` over the solid):

* Undeformed superellipsoid and solid superparaboloid: exact closed forms in
  Beta functions (Jaklic, Leonardis & Solina 2000, ch. 2; checked against
  Monte Carlo in ``tests/test_mass.py``), see :func:`closed_form_mass_properties`.
* Tapered and/or bent superellipsoid (what :func:`mass_properties` always uses
  for superellipsoids, since it reduces exactly to the closed form when
  ``Kx = Ky = 0`` and ``k = 0`` and keeps the derivatives with respect to
  tapering and bending right at zero): the map canonical -> taper -> bend has
  Jacobian determinant ``(1 + Kx w)(1 + Ky w)(1 - kappa x')`` (``w = z / a3``,
  ``x' = (1 + Kx w) x``), and every integrand is a polynomial in the canonical
  ``x, y`` times a function of ``z`` alone. The ``x, y`` integral over each
  canonical cross-section (a superellipse of radius
  ``rho(w) = (1 - |w|^(2/e1))^(e1/2)``) is closed form; the remaining functions
  of ``z`` (the taper polynomials times ``cos``/``sin`` of ``kappa z``) are
  expanded in their Taylor series in ``w`` to degree :data:`SERIES_DEGREE`, and
  each power integrates exactly:
  ``int_{-1}^{1} w^n rho^k dw = e1 B(e1 (n + 1) / 2, e1 k / 2 + 1)`` (n even).
  The truncation error is about ``(2 |kappa| a3)^(N+1) / (N+1)!`` relative,
  at round-off for any bend radius above ``a3 / 5`` (far tighter than a valid
  bend needs). There is no grid over the shape exponents, so ``e1, e2`` down to
  0.1 (near-boxes) are as accurate as spheres. Cost: about 17 us per SQ on one
  CPU core under ``jit(vmap(...))``.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence, Union

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import gammaln

from ._superquadric import (
    SUPERPARABOLOID,
    Superquadric,
    to_canonical,
    from_canonical,
)

__all__ = [
    "MassProperties",
    "SERIES_DEGREE",
    "volume",
    "mass_properties",
    "closed_form_mass_properties",
    "tool_mass_properties",
    "monte_carlo_mass_properties",
]

#: Degree in ``w = z / a3`` of the Taylor expansions used for bent SQs.
SERIES_DEGREE = 48


class MassProperties(NamedTuple):
    """Mass properties of a solid (one SQ or a whole tool), uniform density.

    Attributes:
      mass: ``()`` kg.
      com: ``(3,)`` m, centre of mass in the cloud frame (the frame the SQs are in).
      inertia: ``(3, 3)`` kg m^2, inertia tensor about ``com``, cloud-frame axes.
      volume: ``()`` m^3 (for a tool, the sum of the part volumes).
    """

    mass: jax.Array  # () kg
    com: jax.Array  # (3,) m, cloud frame
    inertia: jax.Array  # (3, 3) kg m^2 about the com, cloud-frame axes
    volume: jax.Array  # () m^3


class _Moments(NamedTuple):
    """Unit-density moments of a solid about its local origin, local axes."""

    m0: jax.Array  # () m^3, int dV
    m1: jax.Array  # (3,) m^4, int p dV
    m2: jax.Array  # (3, 3) m^5, int p p^T dV


# ---------------------------------------------------------------- closed forms


def _beta(a: jax.Array, b: jax.Array) -> jax.Array:
    """Beta function ``B(a, b)`` for ``a, b > 0`` (arguments here stay below ~60).

    Through ``gammaln`` rather than ``jax.scipy.special.betaln``: about
    ``1e-13`` relative here, where ``betaln`` (jax 0.10) is off by up to
    ``1.3e-6`` (e.g. at ``a = 8.07, b = 2.51``, against SciPy), and its gradient
    compiles several times faster.
    """
    return jnp.exp(gammaln(a) + gammaln(b) - gammaln(a + b))


def _section_moment(p: int, q: int, e2: jax.Array) -> jax.Array:
    """``int x^p y^q dx dy`` over the unit superellipse ``|x|^(2/e2) + |y|^(2/e2) <= 1``.

    For even ``p, q``: ``e2^2 G((p+1) e2/2) G((q+1) e2/2) / G((p+q+2) e2/2 + 1)``.
    """
    h = 0.5 * e2
    return e2 * e2 * jnp.exp(gammaln((p + 1) * h) + gammaln((q + 1) * h) - gammaln((p + q + 2) * h + 1.0))


def _superellipsoid_moments_closed(scale: jax.Array, shape: jax.Array) -> _Moments:
    """Closed-form moments of the undeformed superellipsoid (Jaklic et al. 2000).

    ``V = 2 a1 a2 a3 e1 e2 B(e1/2 + 1, e1) B(e2/2, e2/2)``,
    ``int x^2 = 1/2 a1^3 a2 a3 e1 e2 B(3 e2/2, e2/2) B(e1/2, 2 e1 + 1)``,
    ``int y^2`` the same with ``a1 a2^3``,
    ``int z^2 = 2 a1 a2 a3^3 e1 e2 B(e2/2, e2/2 + 1) B(3 e1/2, e1 + 1)``.

    These are the general ``int x^p y^q z^r = a1^(p+1) a2^(q+1) a3^(r+1) M(p, q)
    e1 B(e1 (r+1)/2, e1 (p+q+2)/2 + 1)`` (``M``: :func:`_section_moment`) at
    ``(p, q, r) = (2, 0, 0), (0, 2, 0), (0, 0, 2)``; ``int y^2`` has the same Beta
    arguments as ``int x^2`` (``B`` is symmetric). About the centre,
    ``Ixx = rho (int y^2 + int z^2)``, ``Iyy = rho (int x^2 + int z^2)``,
    ``Izz = rho (int x^2 + int y^2)``.
    """
    a1, a2, a3 = scale[0], scale[1], scale[2]
    e1, e2 = shape[0], shape[1]
    c = a1 * a2 * a3 * e1 * e2
    v = 2.0 * c * _beta(0.5 * e1 + 1.0, e1) * _beta(0.5 * e2, 0.5 * e2)
    sxy = 0.5 * c * _beta(1.5 * e2, 0.5 * e2) * _beta(0.5 * e1, 2.0 * e1 + 1.0)
    sz = 2.0 * c * a3 * a3 * _beta(0.5 * e2, 0.5 * e2 + 1.0) * _beta(1.5 * e1, e1 + 1.0)
    m2 = jnp.diag(jnp.stack([a1 * a1 * sxy, a2 * a2 * sxy, sz]))
    return _Moments(v, jnp.zeros(3, dtype=v.dtype), m2)


def _superparaboloid_moments(scale: jax.Array, shape: jax.Array) -> _Moments:
    """Closed-form moments of the solid superparaboloid, apex at 0, rim at ``z = a3``.

    The section at ``z`` is a superellipse (exponent ``e2``) of half-axes
    ``a1 (z/a3)^(e1/2)``, ``a2 (z/a3)^(e1/2)``, so
    ``int x^p y^q z^r = a1^(p+1) a2^(q+1) a3^(r+1) M(p, q) / (r + 1 + e1 (p+q+2)/2)``
    with ``M`` the unit-superellipse moment. Hence
    ``V = a1 a2 a3 e2 B(e2/2, e2/2) / (1 + e1)``, centroid ``z = a3 (1 + e1) / (2 + e1)``,
    ``int x^2 = a1^3 a2 a3 e2 B(3 e2/2, e2/2) / (2 (1 + 2 e1))`` (``y``: ``a1 a2^3``),
    ``int z^2 = a1 a2 a3^3 e2 B(e2/2, e2/2) / (3 + e1)``.
    """
    a1, a2, a3 = scale[0], scale[1], scale[2]
    e1, e2 = shape[0], shape[1]
    base = a1 * a2 * a3 * e2 * _beta(0.5 * e2, 0.5 * e2)
    v = base / (1.0 + e1)
    mz = a3 * base / (2.0 + e1)
    sxy = a1 * a2 * a3 * e2 * _beta(1.5 * e2, 0.5 * e2) / (2.0 * (1.0 + 2.0 * e1))
    sz = a3 * a3 * base / (3.0 + e1)
    zero = jnp.zeros((), dtype=v.dtype)
    m1 = jnp.stack([zero, zero, mz])
    m2 = jnp.diag(jnp.stack([a1 * a1 * sxy, a2 * a2 * sxy, sz]))
    return _Moments(v, m1, m2)


# ------------------------------------------------- deformed superellipsoid


def _poly_mul(a: Sequence[jax.Array], b: Sequence[jax.Array]) -> list[jax.Array]:
    """Product of two short polynomials given as coefficient lists (lowest power first)."""
    out = [jnp.zeros_like(a[0]) for _ in range(len(a) + len(b) - 1)]
    for i, ai in enumerate(a):
        for j, bj in enumerate(b):
            out[i + j] = out[i + j] + ai * bj
    return out


def _shifted_weights(poly: Sequence[jax.Array], j: jax.Array, n: int) -> jax.Array:
    """``(n,)`` weights ``W[m] = sum_i poly[i] j[m + i]``: ``int (poly * s) = s . W`` for a series ``s``."""
    return sum(p * j[i : i + n] for i, p in enumerate(poly))


def _superellipsoid_moments_deformed(
    scale: jax.Array, shape: jax.Array, taper_xy: jax.Array, kappa: jax.Array
) -> _Moments:
    """Moments of a tapered-then-bent superellipsoid in its local frame (exact series).

    With canonical ``(x, y, z)``, ``w = z/a3``, ``tx = 1 + Kx w``, ``ty = 1 + Ky w``,
    ``x' = tx x``, ``theta = kappa z``, ``C = cos theta``, ``S = sin theta``,
    ``Cm = (1 - C)/kappa``, ``Sk = S/kappa``: the local point is
    ``X = x' C + Cm``, ``Y = ty y``, ``Z = Sk - x' S`` and ``dV = tx ty (1 - kappa x') dV0``.
    Keeping the terms even in ``x`` and ``y`` (the others integrate to zero):

    ``V    = int D``,  ``D = tx ty``
    ``int X  = int D (Cm - kappa C x'^2)``,   ``int Z = int D (Sk + kappa S x'^2)``
    ``int XX = int D (Cm^2 + (3C^2 - 2C) x'^2)``, ``int YY = int D ty^2 y^2``
    ``int ZZ = int D (Sk^2 + 3 S^2 x'^2)``,   ``int XZ = int D (Cm Sk + (S - 3CS) x'^2)``
    and ``int Y = int XY = int YZ = 0``. The trigonometric factors are power
    series in ``w`` with coefficients written in closed form (double-angle
    identities, e.g. ``Cm^2 = (3/2 - 2C + cos(2 theta)/2) / kappa^2``), each
    smooth through ``kappa = 0``; the taper polynomials (degree <= 4) multiply
    exactly.
    """
    a1, a2, a3 = scale[0], scale[1], scale[2]
    e1, e2 = shape[0], shape[1]
    n = SERIES_DEGREE + 1
    m = np.arange(n)
    even, odd = m % 2 == 0, m % 2 == 1
    sgn_e = np.where(m % 4 == 0, 1.0, -1.0)  # (-1)^(m/2), even m
    sgn_o = np.where(m % 4 == 1, 1.0, -1.0)  # (-1)^((m-1)/2), odd m
    pow2 = 2.0 ** m

    lam = kappa * a3  # bend angle per unit w
    dt = lam.dtype
    # c[m] = lam^m / m! by a cumulative product (smooth and exact at lam = 0);
    # e[m] = lam^(m-2) / m! for m >= 2 (0 below).
    c = jnp.cumprod(jnp.concatenate([jnp.ones(1, dt), lam / jnp.arange(1, n, dtype=dt)]))
    mm1 = np.maximum(m * (m - 1), 1).astype(float)
    e = jnp.concatenate([jnp.zeros(2, dt), c[:-2]]) / mm1
    d = jnp.concatenate([jnp.zeros(1, dt), c[:-1]]) / np.maximum(m, 1)  # lam^(m-1)/m!
    cos_s = jnp.asarray(np.where(even, sgn_e, 0.0)) * c
    sin_s = jnp.asarray(np.where(odd, sgn_o, 0.0)) * c
    cos2 = jnp.asarray(np.where(even, sgn_e * pow2, 0.0)) * c  # cos(2 theta)
    sin2 = jnp.asarray(np.where(odd, sgn_o * pow2, 0.0)) * c  # sin(2 theta)
    one = jnp.asarray((m == 0).astype(float))
    cc = 0.5 * (one + cos2)  # C^2
    ss = 0.5 * (one - cos2)  # S^2
    cs = 0.5 * sin2  # C S
    sk = a3 * jnp.asarray(np.where(odd, sgn_o, 0.0)) * d  # S / kappa
    cm = a3 * jnp.asarray(np.where(even & (m >= 2), -sgn_e, 0.0)) * d  # (1 - C) / kappa
    a3sq = a3 * a3
    cm2 = a3sq * jnp.asarray(np.where(even, sgn_e * (0.5 * pow2 - 2.0), 0.0)) * e  # Cm^2
    sk2 = a3sq * jnp.asarray(np.where(even, -sgn_e * 0.5 * pow2, 0.0)) * e  # Sk^2
    cmsk = a3sq * jnp.asarray(np.where(odd, sgn_o * (1.0 - 0.5 * pow2), 0.0)) * e  # Cm Sk

    onek = jnp.ones_like(a3)
    tx, ty = [onek, taper_xy[0]], [onek, taper_xy[1]]
    dd = _poly_mul(tx, ty)
    dx2 = _poly_mul(dd, _poly_mul(tx, tx))
    dy2 = _poly_mul(dd, _poly_mul(ty, ty))

    # int_{-1}^{1} w^m rho(w)^k dw, k = 2 (section area) and 4 (section x^2, y^2), m < n + 4
    mf = np.arange(n + 4, dtype=float)
    ev = jnp.asarray(mf % 2 == 0)

    def wint(k: float) -> jax.Array:
        return jnp.where(ev, e1 * _beta(0.5 * e1 * (mf + 1.0), 0.5 * e1 * k + 1.0), 0.0)

    j2, j4 = wint(2.0), wint(4.0)
    a00 = a1 * a2 * _section_moment(0, 0, e2) * a3
    a20 = a1**3 * a2 * _section_moment(2, 0, e2) * a3
    a02 = a1 * a2**3 * _section_moment(0, 2, e2) * a3
    w_d = a00 * _shifted_weights(dd, j2, n)  # integrates D * series (times the section area)
    w_x = a20 * _shifted_weights(dx2, j4, n)  # integrates D tx^2 * series (times section x^2)

    v = w_d[0]
    mx = jnp.dot(cm, w_d) - kappa * jnp.dot(cos_s, w_x)
    mz = jnp.dot(sk, w_d) + kappa * jnp.dot(sin_s, w_x)
    sxx = jnp.dot(cm2, w_d) + jnp.dot(3.0 * cc - 2.0 * cos_s, w_x)
    syy = a02 * sum(p * j4[i] for i, p in enumerate(dy2))
    szz = jnp.dot(sk2, w_d) + jnp.dot(3.0 * ss, w_x)
    sxz = jnp.dot(cmsk, w_d) + jnp.dot(sin_s - 3.0 * cs, w_x)
    zero = jnp.zeros_like(v)
    m1 = jnp.stack([mx, zero, mz])
    m2 = jnp.stack(
        [jnp.stack([sxx, zero, sxz]), jnp.stack([zero, syy, zero]), jnp.stack([sxz, zero, szz])]
    )
    return _Moments(v, m1, m2)


# ---------------------------------------------------------------- public API


def _local_moments(sq: Superquadric) -> _Moments:
    """Unit-density local-frame moments of ``sq`` (deformations included)."""
    ell = _superellipsoid_moments_deformed(sq.scale, sq.shape, sq.effective_taper, sq.curvature)
    par = _superparaboloid_moments(sq.scale, sq.shape)
    is_par = sq.kind == SUPERPARABOLOID
    return jax.tree.map(lambda a, b: jnp.where(is_par, a, b), par, ell)


def _from_moments(sq: Superquadric, mom: _Moments, density: jax.Array) -> MassProperties:
    """Local moments -> mass, cloud-frame com and inertia about the com."""
    v = mom.m0
    c_loc = mom.m1 / v
    cov = mom.m2 / v - jnp.outer(c_loc, c_loc)  # (3, 3) m^2, central second moment per unit volume
    mass = density * v
    i_loc = mass * (jnp.trace(cov) * jnp.eye(3, dtype=cov.dtype) - cov)
    r = sq.rotation
    inertia = r @ i_loc @ r.T
    inertia = 0.5 * (inertia + inertia.T)
    return MassProperties(mass=mass, com=r @ c_loc + sq.centre, inertia=inertia, volume=v)


def volume(sq: Superquadric) -> jax.Array:
    """Volume (m^3) of one SQ, tapering and bending included: ``()``."""
    return _local_moments(sq).m0


def mass_properties(sq: Superquadric, density: jax.Array | float) -> MassProperties:
    """Mass, centre of mass and inertia of one solid SQ of uniform ``density`` (kg/m^3).

    Superellipsoids use the exact tapering/bending series (module docstring),
    which equals the Jaklic closed form when undeformed; superparaboloids use
    their closed form (tapering/bending never apply to them). Bending is only
    meaningful while the solid stays on one side of the bending centre
    (``|k|`` larger than the tapered x half-width); beyond that the Jacobian
    changes sign and the result is a signed, non-physical volume.

    Args:
      sq: one :class:`Superquadric` (no batch axes; vmap for batches).
      density: ``()`` kg/m^3.

    Returns:
      :class:`MassProperties` in the SQ's cloud frame.
    """
    return _from_moments(sq, _local_moments(sq), jnp.asarray(density))


def closed_form_mass_properties(sq: Superquadric, density: jax.Array | float) -> MassProperties:
    """Textbook closed forms, IGNORING any tapering and bending of ``sq``.

    Superellipsoid: Jaklic et al. (2000) Beta-function formulas
    (``Ixx = rho (Sy + Sz)``, ``Iyy = rho (Sx + Sz)``, ``Izz = rho (Sx + Sy)`` about the
    centre); superparaboloid: see :func:`_superparaboloid_moments`. Equal to
    :func:`mass_properties` for undeformed SQs; kept as the reference formulas.
    """
    ell = _superellipsoid_moments_closed(sq.scale, sq.shape)
    par = _superparaboloid_moments(sq.scale, sq.shape)
    is_par = sq.kind == SUPERPARABOLOID
    mom = jax.tree.map(lambda a, b: jnp.where(is_par, a, b), par, ell)
    return _from_moments(sq, mom, jnp.asarray(density))


def _combine(parts: Sequence[MassProperties], weights: Sequence[jax.Array], mass: jax.Array) -> MassProperties:
    """Share ``mass`` over parts by ``weights`` (volumes) and combine by the parallel-axis theorem."""
    wsum = sum(weights)
    ms = [mass * w / wsum for w in weights]
    com = sum(m * p.com for m, p in zip(ms, parts)) / mass
    eye = jnp.eye(3, dtype=com.dtype)
    inertia = jnp.zeros((3, 3), dtype=com.dtype)
    for m, p, w in zip(ms, parts, weights):
        d = p.com - com
        # per-unit-mass part inertia, so a part of zero weight contributes nothing
        i_unit = p.inertia / p.mass
        inertia = inertia + m * (i_unit + jnp.dot(d, d) * eye - jnp.outer(d, d))
    return MassProperties(mass=mass, com=com, inertia=inertia, volume=wsum)


def tool_mass_properties(
    grasp: Superquadric,
    action: Superquadric,
    mass: jax.Array | float,
    single_part: bool | jax.Array = False,
) -> MassProperties:
    """Mass properties of a two-part tool of total ``mass`` (kg) and uniform density.

    The mass is shared in proportion to the part volumes, the centre of mass is
    the volume-weighted mean of the part centres of mass, and the inertia is
    taken about the tool's centre of mass by the parallel-axis theorem; all in
    the frame both SQs are expressed in. Overlap between the two parts is
    IGNORED: a region inside both counts twice (the parts are treated as two
    separate solids of the same density).

    Args:
      grasp, action: one :class:`Superquadric` each, in the same frame.
      mass: ``()`` kg, the whole tool's mass.
      single_part: ``True`` (a Python bool or a traced ``()`` bool) for a p-tool
        whose grasp and action are the same SQ; then only ``grasp`` counts.

    Returns:
      :class:`MassProperties`; ``volume`` is the sum of the counted part volumes (m^3).
    """
    mass = jnp.asarray(mass, dtype=jnp.result_type(float))
    pg = mass_properties(grasp, 1.0)
    pa = mass_properties(action, 1.0)
    wa = jnp.where(jnp.asarray(single_part), 0.0, pa.volume)
    return _combine([pg, pa], [pg.volume, wa], mass)


# ---------------------------------------------------------------- Monte Carlo


def _canonical_box_surface(sq: Superquadric, n: int = 24) -> jax.Array:
    """``(6 n^2, 3)`` grid points on the faces of the canonical bounding box of ``sq``."""
    a = sq.scale
    zlo = jnp.where(sq.kind == SUPERPARABOLOID, 0.0, -a[2])
    lo = jnp.stack([-a[0], -a[1], zlo])
    hi = a
    t = jnp.linspace(0.0, 1.0, n)
    u, v = jnp.meshgrid(t, t, indexing="ij")
    u, v = u.ravel(), v.ravel()
    faces = []
    for axis in range(3):
        o1, o2 = [i for i in range(3) if i != axis]
        for side in (lo, hi):
            cols = [None, None, None]
            cols[axis] = jnp.full_like(u, side[axis])
            cols[o1] = lo[o1] + u * (hi[o1] - lo[o1])
            cols[o2] = lo[o2] + v * (hi[o2] - lo[o2])
            faces.append(jnp.stack(cols, axis=-1))
    return jnp.concatenate(faces, axis=0)


def _bounding_box(sqs: Sequence[Superquadric]) -> tuple[jax.Array, jax.Array]:
    pts = jnp.concatenate(
        [jax.vmap(from_canonical, (None, 0))(s, _canonical_box_surface(s)) for s in sqs], axis=0
    )
    lo, hi = pts.min(0), pts.max(0)
    pad = 0.02 * (hi - lo).max()
    return lo - pad, hi + pad


def _inside(sq: Superquadric, x: jax.Array) -> jax.Array:
    """Whether cloud-frame point ``x`` lies in the solid ``sq`` (superparaboloid: below its rim).

    Evaluates the inside-outside function of the canonical point exactly, with
    plain ``|.| ** p`` (no smoothing epsilon: this is never differentiated).
    :func:`~ptool_jax._superquadric.inside_outside_canonical` adds ``1e-12``
    under the outer power ``(.)^(e2/e1)``, which biases ``F`` by up to
    ``1e-12^(e2/e1)`` (0.25 for ``e2/e1 = 0.05``) near the z axis; that would
    bias the reference volumes by a few percent for such shapes.
    """
    q = to_canonical(sq, x)
    a, e1, e2 = sq.scale, sq.shape[0], sq.shape[1]
    g = jnp.abs(q[0] / a[0]) ** (2.0 / e2) + jnp.abs(q[1] / a[1]) ** (2.0 / e2)
    r = g ** (e2 / e1)
    zn = q[2] / a[2]
    in_par = (r - zn < 0.0) & (zn <= 1.0)
    in_ell = r + jnp.abs(zn) ** (2.0 / e1) < 1.0
    return jnp.where(sq.kind == SUPERPARABOLOID, in_par, in_ell)


def _mc_sums(sqs: Sequence[Superquadric], lo, hi, key, n_chunks: int, chunk: int):
    """Sums of weight, weight * p, weight * p p^T over uniform samples (p relative to the box centre)."""
    mid = 0.5 * (lo + hi)

    def body(carry, i):
        u = jax.random.uniform(jax.random.fold_in(key, i), (chunk, 3), dtype=lo.dtype)
        x = lo + u * (hi - lo)
        w = sum(jax.vmap(_inside, (None, 0))(s, x).astype(x.dtype) for s in sqs)
        p = x - mid
        s0, s1, s2 = carry
        return (s0 + w.sum(), s1 + w @ p, s2 + (p * w[:, None]).T @ p), None

    z = jnp.zeros((), lo.dtype)
    init = (z, jnp.zeros(3, lo.dtype), jnp.zeros((3, 3), lo.dtype))
    (s0, s1, s2), _ = jax.lax.scan(body, init, jnp.arange(n_chunks))
    return s0, s1, s2, mid


_mc_sums_jit = jax.jit(_mc_sums, static_argnames=("n_chunks", "chunk"))


def monte_carlo_mass_properties(
    sq_or_pair: Union[Superquadric, tuple[Superquadric, Superquadric]],
    mass: jax.Array | float,
    key: jax.Array,
    n: int = 2**22,
    chunk: int = 2**18,
) -> MassProperties:
    """Reference mass properties by uniform rejection sampling (tests only; not differentiable).

    Samples ``n`` points uniformly in a bounding box of the SQ(s) in their
    cloud frame and keeps those inside (:func:`_inside`, via the SQ's
    inside-outside function). For a pair ``(grasp, action)`` every sample
    counts once per part that contains it, matching
    :func:`tool_mass_properties`'s "overlap ignored". Statistical error is about
    ``sqrt((1 - f) / (f n))`` relative, ``f`` the filled fraction of the box.

    Args:
      sq_or_pair: one :class:`Superquadric` or a ``(grasp, action)`` tuple.
      mass: ``()`` kg, total mass.
      key: PRNG key.
      n: number of samples (rounded up to a multiple of ``chunk``).
      chunk: samples per step (bounds memory).
    """
    sqs = (sq_or_pair,) if isinstance(sq_or_pair, Superquadric) else tuple(sq_or_pair)
    lo, hi = _bounding_box(sqs)
    n_chunks = max(1, math.ceil(n / chunk))
    s0, s1, s2, mid = _mc_sums_jit(sqs, lo, hi, key, n_chunks=n_chunks, chunk=chunk)
    box_vol = jnp.prod(hi - lo)
    vol = box_vol * s0 / (n_chunks * chunk)
    mean = s1 / s0
    cov = s2 / s0 - jnp.outer(mean, mean)
    mass = jnp.asarray(mass, dtype=lo.dtype)
    inertia = mass * (jnp.trace(cov) * jnp.eye(3, dtype=cov.dtype) - cov)
    return MassProperties(mass=mass, com=mean + mid, inertia=inertia, volume=vol)
