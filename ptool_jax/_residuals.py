"""Per-point residuals of the superquadric fit and their Jacobians, for the LM solver.

Points are passed coordinate-major, ``qT`` ``(3, M)`` (normalised PCA frame of
:mod:`._fit`), so every operation is elementwise over ``M`` points and vectorises on
CPU: with points as ``(M, 3)`` rows the same residual ran 3x slower, and forward-mode
``jax.jacfwd`` of it 5-12x slower than the closed-form Jacobians here (measured, blocks of
16 clouds x 300 points, float32).

Parameter layout ``x`` ``(14,)``: log scales (3), shape ``e1, e2`` (2), a rotation vector
(3) composed after the start frame ``R0``, centre (3), tapering ``Kx, Ky`` (2), bending
curvature (1). A point's local coordinates are ``p = R^T (q - t)`` with
``R = R0 rotvec(w)``; the canonical ones ``c`` undo bending then tapering (:mod:`._deform`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._deform import unbend, untaper
from ._rotation import rotvec_to_matrix
from ._superquadric import _EPS, _section_term, paraboloid_value_and_grad

__all__ = ["local_points", "undeform", "ellipsoid_residuals", "ellipsoid_jacobian", "paraboloid_local",
           "paraboloid_residuals", "paraboloid_jacobian", "VARIANTS", "PARABOLOID_DISTANCES"]

#: Deformations of the superellipsoid residual: ``"plain"``, ``"tapered"``, ``"bent"``.
VARIANTS = ("plain", "tapered", "bent")
# the parameter layout (also the solver's, :mod:`._fit`)
_LOGA, _E, _W, _T, _K, _B = slice(0, 3), slice(3, 5), slice(5, 8), slice(8, 11), slice(11, 13), 13


def _offsets_and_local(R: jax.Array, x: jax.Array, qT: jax.Array) -> tuple[list, jax.Array]:
    """The offsets ``q - t`` (3 of ``(M,)``) and the local points ``R^T (q - t)`` ``(3, M)``."""
    d = [qT[i] - x[8 + i] for i in range(3)]
    return d, jnp.stack([d[0] * R[0, j] + d[1] * R[1, j] + d[2] * R[2, j] for j in range(3)])


def local_points(x: jax.Array, R0: jax.Array, qT: jax.Array) -> jax.Array:
    """``(3, M)`` local (deformed-frame) coordinates ``R^T (q - t)`` of the points ``qT`` ``(3, M)``."""
    return _offsets_and_local(R0 @ rotvec_to_matrix(x[_W]), x, qT)[1]


def undeform(p: jax.Array, x: jax.Array, variant: str) -> jax.Array:
    """Undo the ``variant``'s deformation (bending or tapering; none for ``"plain"`` and
    ``"paraboloid"``) of local points ``p`` ``(3, M)``."""
    if variant == "bent":
        return unbend(p, x[_B])
    if variant == "tapered":
        return untaper(p, x[_K], jnp.exp(x[2]))
    return p


def _canonical_terms(c: jax.Array, a: jax.Array, e: jax.Array, cost: str):
    """Residual ``r`` ``(M,)`` at canonical points ``c`` ``(3, M)`` and its partial
    derivatives: by ``c`` (list of 3 ``(M,)``), by the log scales (3) and by ``e`` (2),
    the canonical point held fixed."""
    e1, e2 = e[0], e[1]
    tx, ty, tz = c[0] / a[0], c[1] / a[1], c[2] / a[2]
    sx, sy, sz = tx * tx + _EPS, ty * ty + _EPS, tz * tz + _EPS
    lx, ly, lz = 0.5 * jnp.log(sx), 0.5 * jnp.log(sy), 0.5 * jnp.log(sz)  # log |t|
    u, v, pos, s, g = _section_term(tx, ty, e1, e2)
    h = jnp.exp((2.0 / e1) * lz)
    F = g + h
    logF = jnp.log(F)
    gs = jnp.where(pos, g / s, 0.0)
    dF_dc = [(2.0 / e1) * gs * u * tx / (sx * a[0]), (2.0 / e1) * gs * v * ty / (sy * a[1]),
             (2.0 / e1) * h * tz / (sz * a[2])]
    dF_dla = [-(2.0 / e1) * gs * u * (tx * tx / sx), -(2.0 / e1) * gs * v * (ty * ty / sy),
              -(2.0 / e1) * h * (tz * tz / sz)]
    ls = jnp.log(s)
    dF_de = [-(e2 / (e1 * e1)) * g * ls - (2.0 / (e1 * e1)) * h * lz,
             -(2.0 / (e1 * e2)) * gs * (u * lx + v * ly) + g * ls / e1]
    if cost == "solina":
        # r = sqrt(a1 a2 a3) (F^e1 - 1)
        K = jnp.sqrt(a[0] * a[1] * a[2])
        Fe = jnp.exp(e1 * logF)
        r = K * (Fe - 1.0)
        dr_dF = K * e1 * Fe / F
        dr_dc = [dr_dF * d for d in dF_dc]
        dr_dla = [dr_dF * d + 0.5 * r for d in dF_dla]
        dr_de = [dr_dF * dF_de[0] + K * Fe * logF, dr_dF * dF_de[1]]
    else:
        # radial: r = |c| (1 - F^(-e1/2))
        nrm = jnp.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + 1e-12)
        Fm = jnp.exp(-0.5 * e1 * logF)
        r = nrm * (1.0 - Fm)
        dr_dF = 0.5 * e1 * nrm * Fm / F
        o = (1.0 - Fm) / nrm
        dr_dc = [dr_dF * d + o * ci for d, ci in zip(dF_dc, (c[0], c[1], c[2]))]
        dr_dla = [dr_dF * d for d in dF_dla]
        dr_de = [dr_dF * dF_de[0] + 0.5 * nrm * Fm * logF, dr_dF * dF_de[1]]
    return r, dr_dc, dr_dla, dr_de


def ellipsoid_residuals(x: jax.Array, R0: jax.Array, qT: jax.Array, variant: str = "plain",
                        cost: str = "solina") -> jax.Array:
    """``(M,)`` residuals of a superellipsoid fit (``variant`` of :data:`VARIANTS` and ``cost``
    are static).

    ``cost="solina"``: the Solina-Bajcsy residual ``sqrt(a1 a2 a3) (F^e1 - 1)`` (the
    paper's). ``cost="radial"``: the radial Euclidean distance ``|c| (1 - F^(-e1/2))``
    from the point to the surface along the ray through the centre (Jaklic et al.
    2000, ch. 4), in the canonical frame. The Solina-Bajcsy residual shrinks for
    every point as ``e1 -> 0``, so under outliers it drives fits to boxes; the
    radial distance does not.
    """
    c = undeform(local_points(x, R0, qT), x, variant)
    return _canonical_terms(c, jnp.exp(x[_LOGA]), x[_E], cost)[0]


def _pose(x: jax.Array, R0: jax.Array, qT: jax.Array):
    """Local points ``p`` ``(3, M)``, the offsets ``q - t`` (3 of ``(M,)``), ``R`` and ``dR/dw_k`` ``(3, 3, 3)``."""
    w = x[_W]
    R = R0 @ rotvec_to_matrix(w)
    dR = jnp.einsum("ij,jkl->lik", R0, jax.jacfwd(rotvec_to_matrix)(w))
    d, p = _offsets_and_local(R, x, qT)
    return p, d, R, dR


def _with_pose_columns(r: jax.Array, cols: dict, dr_dp: list, d: list, R: jax.Array, dR: jax.Array,
                       free: np.ndarray) -> tuple[jax.Array, jax.Array]:
    """Add the rotation and centre derivatives (from ``dr/dp``, 3 of ``(M,)``) to ``cols`` and stack
    the ``free`` ones: ``(r, Jt (F, M))``."""
    gx, gy, gz = dr_dp
    for k in range(3):  # p = R^T (q - t): dp_j / dw_k = sum_i d_i dR_k[i, j]
        dp = [d[0] * dR[k, 0, j] + d[1] * dR[k, 1, j] + d[2] * dR[k, 2, j] for j in range(3)]
        cols[5 + k] = gx * dp[0] + gy * dp[1] + gz * dp[2]
    for i in range(3):  # dp_j / dt_i = -R[i, j]
        cols[8 + i] = -(gx * R[i, 0] + gy * R[i, 1] + gz * R[i, 2])
    idx = [int(i) for i in np.flatnonzero(np.asarray(free))]
    missing = [i for i in idx if i not in cols]
    if missing:
        raise ValueError(f"no derivative for the free parameters {missing}")
    return r, jnp.stack([cols[i] for i in idx])


def ellipsoid_jacobian(x: jax.Array, R0: jax.Array, qT: jax.Array, free: np.ndarray, variant: str = "plain",
                       cost: str = "solina") -> tuple[jax.Array, jax.Array]:
    """:func:`ellipsoid_residuals` ``r`` ``(M,)`` and its Jacobian, transposed, ``(F, M)`` with respect to the
    ``F`` parameters where the static mask ``free`` ``(14,)`` is 1 (in their order): the
    canonical residual's partial derivatives in closed form, the deformation's by forward
    mode (a few elementwise tangents), the pose's by the chain rule (``dR/dw`` once)."""
    a, e = jnp.exp(x[_LOGA]), x[_E]
    p, d, R, dR = _pose(x, R0, qT)
    cols: dict[int, jax.Array] = {}
    if variant == "plain":
        r, dr_dp, dr_dla, dr_de = _canonical_terms(p, a, e, cost)
    else:
        r, dr_dc, dr_dla, dr_de = _canonical_terms(undeform(p, x, variant), a, e, cost)
        chain = lambda dc: sum(dr_dc[i] * dc[i] for i in range(3))  # noqa: E731
        dr_dp = [chain(jax.jvp(lambda pp: undeform(pp, x, variant), (p,), (jnp.zeros_like(p).at[j].set(1.0),))[1])
                 for j in range(3)]
        # the deformation's own parameters; untaper divides by the tapering factor K z / a3 + 1,
        # so a3 (log scale 2) enters there too
        for i in ((13,) if variant == "bent" else (11, 12, 2)):
            dc = chain(jax.jvp(lambda xx: undeform(p, xx, variant), (x,), (jnp.zeros_like(x).at[i].set(1.0),))[1])
            if i == 2:
                dr_dla = [dr_dla[0], dr_dla[1], dr_dla[2] + dc]
            else:
                cols[i] = dc
    for i in range(3):
        cols[i] = dr_dla[i]
    cols[3], cols[4] = dr_de
    return _with_pose_columns(r, cols, dr_dp, d, R, dR, free)


#: Distances of the superparaboloid residual: ``"sampson"`` (first order, ``F / |grad F|``)
#: and ``"profile"`` (Euclidean, in each point's vertical half-plane).
PARABOLOID_DISTANCES = ("sampson", "profile")


def paraboloid_local(p: jax.Array, x: jax.Array, rim: bool = True, distance: str = "sampson") -> jax.Array:
    """:func:`paraboloid_residuals` at local points ``p`` ``(3, M)``."""
    a = jnp.exp(x[_LOGA])
    if distance == "profile":
        return _profile_terms(p, a, x[_E])[0]
    F, grad = paraboloid_value_and_grad(p, a, x[_E])
    sampson = F / jnp.sqrt(jnp.sum(grad * grad, axis=0) + 1e-12)
    return sampson + jnp.maximum(p[2] - a[2], 0.0) if rim else sampson


def paraboloid_residuals(x: jax.Array, R0: jax.Array, qT: jax.Array, rim: bool = True,
                         distance: str = "sampson") -> jax.Array:
    """``(M,)`` residuals of a superparaboloid fit
    (``F = ((x/a1)^(2/e2) + (y/a2)^(2/e2))^(e2/e1) - z/a3``; ``rim`` and ``distance`` static).

    ``distance="sampson"``: the Sampson distance ``F / |grad F|``, the algebraic residual's
    first-order distance, plus (``rim``) how far a point lies above its rim ``z = a3``.
    ``distance="profile"``: the Euclidean distance within the point's vertical half-plane to
    the profile curve there (:func:`_profile_terms`; the curve ends at the rim, so ``rim`` does
    not apply); under noise the Sampson distance biases the fit towards a cone (e1 -> 2), this
    one does not."""
    return paraboloid_local(local_points(x, R0, qT), x, rim, distance)


#: The foot-point search of :func:`_profile_foot`: grid points across the bracket, then
#: safeguarded Newton steps. With 3 and 3 the foot of a point near the surface is converged
#: (``tests/test_residuals.py``); far from it (beyond about the bowl's depth) the search may end
#: short of the nearest point, whose distance it then overestimates, as a robust fit's far
#: points hardly matter. 8 grid points recovered no more of the synthetic noisy bowls and
#: made the residual with its Jacobian about 20% slower (2026-12-23).
FOOT_GRID = 3
FOOT_NEWTON = 3


def _profile_foot(r: jax.Array, z: jax.Array, R: jax.Array, a3: jax.Array, n: jax.Array) -> jax.Array:
    """``(M,)`` the ``u`` in ``[0, 1]`` of the profile point ``(R u, a3 u^n)`` nearest to each
    point ``(r, z)`` of its half-plane (all ``(M,)``; ``a3``, ``n`` scalars).

    The profile rises monotonically, so the nearest point lies between the point's
    horizontal projection onto it (``u = (z/a3)^(1/n)``) and its vertical one (``u = r/R``),
    both clipped to the rim: :data:`FOOT_GRID` points across that bracket, the best of them
    improved by :data:`FOOT_NEWTON` Newton steps kept only where they lower the distance."""
    dt = r.dtype
    u_vert = jnp.clip(r / R, 0.0, 1.0)
    u_horiz = jnp.exp(jnp.log(jnp.clip(z / a3, 1e-30, 1.0)) / n)
    lo, hi = jnp.minimum(u_vert, u_horiz), jnp.maximum(u_vert, u_horiz)

    def dist2(u):
        return (R * u - r) ** 2 + (a3 * jnp.exp(n * jnp.log(jnp.maximum(u, 1e-30))) - z) ** 2

    grid = lo + (hi - lo) * jnp.linspace(0.0, 1.0, FOOT_GRID, dtype=dt)[:, None]  # (G, M)
    d_grid = dist2(grid)
    best = jnp.argmin(d_grid, axis=0)[None]
    u, du = jnp.take_along_axis(grid, best, 0)[0], jnp.take_along_axis(d_grid, best, 0)[0]
    for _ in range(FOOT_NEWTON):
        us = jnp.maximum(u, 1e-30)
        rise = a3 * jnp.exp(n * jnp.log(us))  # a3 u^n
        slope = n * rise / us  # its derivative
        h = rise - z
        d1 = R * (R * us - r) + h * slope
        d2 = R * R + slope * slope + h * slope * (n - 1.0) / us
        step = jnp.clip(us - d1 / jnp.where(d2 > 0, d2, jnp.inf), lo, hi)
        d_step = dist2(step)
        better = d_step < du
        u, du = jnp.where(better, step, u), jnp.where(better, d_step, du)
    return u


def _profile_terms(p: jax.Array, a: jax.Array, e: jax.Array):
    """The profile distance of a superparaboloid at local points ``p`` ``(3, M)`` and its
    partial derivatives, as :func:`_paraboloid_terms` returns them.

    A point at horizontal distance ``r`` from the axis, in the direction whose cross-section
    (the superellipse ``a1, a2, e2``) reaches radius ``R`` at the rim, sees in its vertical
    half-plane the profile ``(R u, a3 u^(2/e1))``, ``u`` in ``[0, 1]`` (``u = 1``: the rim).
    The residual is its distance to that curve (:func:`_profile_foot`), negative inside the
    bowl: the Euclidean distance where the cross-section is a circle, the radial one's
    counterpart otherwise. The foot ``u*`` minimises the distance, so the derivatives hold
    it fixed (the envelope theorem)."""
    e1, e2 = e[0], e[1]
    r = jnp.sqrt(p[0] * p[0] + p[1] * p[1] + 1e-24)
    cx, cy = p[0] / r, p[1] / r
    tx, ty = cx / a[0], cy / a[1]
    sx, sy = tx * tx + _EPS, ty * ty + _EPS
    lsx, lsy = jnp.log(sx), jnp.log(sy)
    U, V = jnp.exp(lsx / e2), jnp.exp(lsy / e2)  # |tx|^(2/e2), |ty|^(2/e2)
    S = U + V
    lS = jnp.log(S)
    R = jnp.exp(-0.5 * e2 * lS)  # the rim cross-section's radius in this direction
    n = 2.0 / e1
    z = p[2]
    u = jax.lax.stop_gradient(_profile_foot(r, z, R, a[2], n))
    lu = jnp.log(jnp.maximum(u, 1e-30))
    un = jnp.exp(n * lu)
    A, B = R * u - r, a[2] * un - z
    d = jnp.sqrt(A * A + B * B + 1e-30)
    # inside the bowl (above the profile at the point's radius, F < 0): negative
    inside = z > a[2] * jnp.exp(n * (jnp.log(r) - jnp.log(R)))
    sgn = jnp.where(inside, -1.0, 1.0)
    res = sgn * d
    gA, gB = sgn * A / d, sgn * B / d
    uR = gA * u * R  # times d log R gives the residual's change through R
    # d log R / d cx, cy; cx = px / r, cy = py / r
    lR_cx, lR_cy = -U * tx / (a[0] * sx * S), -V * ty / (a[1] * sy * S)
    dcx = ((1.0 - cx * cx) / r, -cx * cy / r)  # d cx / d px, d cx / d py
    dcy = (-cx * cy / r, (1.0 - cy * cy) / r)
    dr_dp = [uR * (lR_cx * dcx[0] + lR_cy * dcy[0]) - gA * cx,
             uR * (lR_cx * dcx[1] + lR_cy * dcy[1]) - gA * cy,
             -gB]
    dr_dx = [uR * U * tx * tx / (sx * S), uR * V * ty * ty / (sy * S), gB * a[2] * un,
             gB * a[2] * un * lu * (-2.0 / (e1 * e1)),
             uR * (-0.5 * lS + (U * lsx + V * lsy) / (2.0 * e2 * S))]
    return res, dr_dp, dr_dx


def _paraboloid_terms(p: jax.Array, a: jax.Array, e: jax.Array):
    """:func:`paraboloid_local` ``r`` ``(M,)`` at local points ``p`` ``(3, M)`` and its partial
    derivatives in closed form: by ``p`` (list of 3 ``(M,)``) and by the log scales and the
    shape (list of 5, the layout's parameters 0-4), the point held fixed.

    The Sampson distance ``F / |grad F|`` needs second derivatives of ``F``. Every factor of
    ``F`` and ``gx = dF/dx`` is a power, so their differentials are sums of logarithmic ones
    (``gx = K_x tx`` with ``log K_x = log(2/e1) + (e2/e1 - 1) log(u + v) + log u - log s_x -
    log a1``, ``u = s_x^(1/e2)``, ``s_x = tx^2 + eps``, ``tx = x / a1``): a few elementwise
    products per direction, where forward mode pushed 8 tangents through the logarithms and
    exponentials of ``F`` and its gradient (2026-12-22, one core, blocks of 16 clouds: the
    solver with the plain and superparaboloid sub-fits 3.09 -> 2.68 ms per cloud). The same
    values as :func:`paraboloid_local` and its forward-mode derivatives
    (``tests/test_residuals.py``)."""
    e1, e2 = e[0], e[1]
    tx, ty, z = p[0] / a[0], p[1] / a[1], p[2]
    sx, sy = tx * tx + _EPS, ty * ty + _EPS
    lsx, lsy = jnp.log(sx), jnp.log(sy)  # u = sx^(1/e2), v likewise
    u, v, pos, xy_safe, g = _section_term(tx, ty, e1, e2)
    lxy = jnp.log(xy_safe)
    c = jnp.where(pos, (2.0 / e1) * g / xy_safe, 0.0)
    Kx, Ky = c * u / (sx * a[0]), c * v / (sy * a[1])
    gx, gy = Kx * tx, Ky * ty
    F = g - z / a[2]
    nh = jnp.sqrt(gx * gx + gy * gy + 1.0 / (a[2] * a[2]) + 1e-12)
    above = z > a[2]
    r = F / nh + jnp.maximum(z - a[2], 0.0)

    def tangent(dtx=None, dty=None, dla1=None, dla2=None, dla3=None, de1=None, de2=None, dz=None):
        """``dr`` along one direction (``None``: a zero component)."""
        add = lambda *t: sum(x for x in t if x is not None)  # noqa: E731
        dlsx = None if dtx is None else 2.0 * tx * dtx / sx
        dlsy = None if dty is None else 2.0 * ty * dty / sy
        # d log u, d log v (u = sx^(1/e2))
        dlu = add(None if dlsx is None else dlsx / e2, None if de2 is None else -de2 * lsx / (e2 * e2))
        dlv = add(None if dlsy is None else dlsy / e2, None if de2 is None else -de2 * lsy / (e2 * e2))
        dlxy = jnp.where(pos, add(u * dlu, v * dlv) / xy_safe, 0.0)
        # d(e2/e1) log(u + v): the exponent's own change
        dq = add(None if de2 is None else de2 / e1, None if de1 is None else -e2 * de1 / (e1 * e1))
        dexp = None if (de1 is None and de2 is None) else lxy * dq
        dlg = add((e2 / e1) * dlxy, dexp)
        common = add(None if de1 is None else -de1 / e1, (e2 / e1 - 1.0) * dlxy, dexp)
        dgx = Kx * add(tx * add(common, dlu, None if dlsx is None else -dlsx, None if dla1 is None else -dla1), dtx)
        dgy = Ky * add(ty * add(common, dlv, None if dlsy is None else -dlsy, None if dla2 is None else -dla2), dty)
        dN = 2.0 * (gx * dgx + gy * dgy)
        dF = g * dlg
        if dz is not None:
            dF = dF - dz / a[2]
        if dla3 is not None:
            dN = dN - 2.0 * dla3 / (a[2] * a[2])
            dF = dF + (z / a[2]) * dla3
        dr = dF / nh - F * dN / (2.0 * nh * nh * nh)
        rim = add(dz, None if dla3 is None else -a[2] * dla3)
        return dr if isinstance(rim, int) else dr + jnp.where(above, rim, 0.0)

    dr_dp = [tangent(dtx=1.0 / a[0]), tangent(dty=1.0 / a[1]), tangent(dz=1.0)]
    dr_dx = [tangent(dtx=-tx, dla1=1.0), tangent(dty=-ty, dla2=1.0), tangent(dla3=1.0), tangent(de1=1.0),
             tangent(de2=1.0)]
    return r, dr_dp, dr_dx


def paraboloid_jacobian(x: jax.Array, R0: jax.Array, qT: jax.Array, free: np.ndarray,
                        distance: str = "sampson") -> tuple[jax.Array, jax.Array]:
    """:func:`paraboloid_residuals` ``r`` ``(M,)`` and its transposed Jacobian ``(F, M)`` over the ``free``
    parameters: the local derivatives in closed form (:func:`_paraboloid_terms` or
    :func:`_profile_terms`), then the pose's chain rule as in :func:`ellipsoid_jacobian`."""
    p, d, R, dR = _pose(x, R0, qT)
    terms = _profile_terms if distance == "profile" else _paraboloid_terms
    r, dr_dp, dr_dx = terms(p, jnp.exp(x[_LOGA]), x[_E])
    return _with_pose_columns(r, dict(enumerate(dr_dx)), dr_dp, d, R, dR, free)
