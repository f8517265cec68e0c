"""Tests of ptool_jax._mass: closed forms, deformed SQs and tools against Monte Carlo."""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from ptool_jax import _mass  # noqa: E402
from ptool_jax._mass import MassProperties, monte_carlo_mass_properties  # noqa: E402
from ptool_jax._rotation import euler_zyz_to_matrix, matrix_to_euler_zyz  # noqa: E402
from ptool_jax._superquadric import SUPERPARABOLOID, Superquadric, from_canonical  # noqa: E402

MC_N = 2**22  # ~4.2 M samples per reference
MC_KEY = jax.random.PRNGKey(20240611)
TOL = 0.01  # agreement with Monte Carlo
DENSITY = 700.0  # kg/m^3

# jit once at the top (eager op-by-op dispatch would dominate the run time)
mass_properties = jax.jit(_mass.mass_properties)
closed_form_mass_properties = jax.jit(_mass.closed_form_mass_properties)
tool_mass_properties = jax.jit(_mass.tool_mass_properties)
volume = jax.jit(_mass.volume)
_mp = mass_properties


def _rel_fro(a, b) -> float:
    return float(jnp.linalg.norm(a - b) / jnp.linalg.norm(b))


def _assert_matches_mc(sq: Superquadric, key=MC_KEY, tol: float = TOL) -> MassProperties:
    got = _mp(sq, DENSITY)
    ref = monte_carlo_mass_properties(sq, got.mass, key, n=MC_N)
    size = float(jnp.max(sq.scale))
    assert abs(float(got.volume / ref.volume) - 1.0) < tol, (got.volume, ref.volume)
    assert float(jnp.linalg.norm(got.com - ref.com)) / size < tol, (got.com, ref.com)
    assert _rel_fro(got.inertia, ref.inertia) < tol, (got.inertia, ref.inertia)
    np.testing.assert_allclose(got.mass, DENSITY * got.volume, rtol=1e-12)
    return got


# ------------------------------------------------------------ textbook shapes


def test_sphere_textbook_and_mc():
    r = 0.07
    sq = Superquadric.create([r, r, r], [1.0, 1.0], centre=[0.1, -0.2, 0.3])
    got = _assert_matches_mc(sq)
    v = 4.0 / 3.0 * np.pi * r**3
    np.testing.assert_allclose(got.volume, v, rtol=1e-12)
    np.testing.assert_allclose(got.com, [0.1, -0.2, 0.3], atol=1e-14)
    np.testing.assert_allclose(got.inertia, 0.4 * DENSITY * v * r**2 * np.eye(3), rtol=1e-12, atol=1e-18)


def test_ellipsoid_textbook():
    a = np.array([0.05, 0.08, 0.2])
    got = mass_properties(Superquadric.create(a, [1.0, 1.0]), 1.0)
    v = 4.0 / 3.0 * np.pi * a.prod()
    np.testing.assert_allclose(got.volume, v, rtol=1e-12)
    want = v / 5.0 * np.diag([a[1] ** 2 + a[2] ** 2, a[0] ** 2 + a[2] ** 2, a[0] ** 2 + a[1] ** 2])
    np.testing.assert_allclose(got.inertia, want, rtol=1e-12, atol=1e-20)


def _raw_sq(scale, e):
    """An SQ built without Superquadric.create's range check (for e below 0.1)."""
    f = lambda v: jnp.asarray(v, dtype=jnp.float64)  # noqa: E731
    return Superquadric(
        scale=f(scale), shape=f([e, e]), euler_zyz=f([0, 0, 0]), centre=f([0, 0, 0]),
        taper=f([0, 0]), bend=f(0.0), kind=jnp.asarray(0, jnp.int32),
    )


def test_box_limit():
    """e1 = e2 -> 0 approaches the box: V -> 8 a1 a2 a3, I -> m/3 (a2^2 + a3^2), ..."""
    a = np.array([0.04, 0.1, 0.25])
    box_v = 8.0 * a.prod()
    box_i = box_v / 3.0 * np.diag([a[1] ** 2 + a[2] ** 2, a[0] ** 2 + a[2] ** 2, a[0] ** 2 + a[1] ** 2])
    errs = []
    for e in (0.2, 0.1, 0.05, 0.02, 0.01):
        got = mass_properties(_raw_sq(a, e), 1.0)
        errs.append((1.0 - float(got.volume) / box_v, _rel_fro(got.inertia, box_i)))
    errs = np.array(errs)
    assert np.all(errs > 0) and np.all(np.diff(errs, axis=0) < 0)  # from below, monotonically
    assert errs[1, 0] < 0.015 and errs[1, 1] < 0.03  # e = 0.1
    assert errs[-1, 0] < 2e-4 and errs[-1, 1] < 5e-4  # e = 0.01
    # and the near-box at e = 0.1 against Monte Carlo
    _assert_matches_mc(Superquadric.create(a, [0.1, 0.1]))


def test_octahedron():
    """e1 = e2 = 2 is the octahedron |x|/a1 + |y|/a2 + |z|/a3 <= 1: V = 4/3 a1 a2 a3."""
    a = np.array([0.05, 0.08, 0.2])
    got = mass_properties(Superquadric.create(a, [2.0, 2.0]), 1.0)
    v = 4.0 / 3.0 * a.prod()
    np.testing.assert_allclose(got.volume, v, rtol=1e-12)
    # int x^2 dV = a1^3 a2 a3 * 8 * 2 / 5! = (2/15) a1^3 a2 a3
    sx = 2.0 / 15.0 * a[0] ** 3 * a[1] * a[2]
    np.testing.assert_allclose(got.inertia[1, 1] - got.inertia[0, 0], sx / a[0] ** 2 * (a[0] ** 2 - a[1] ** 2), rtol=1e-10)


# ------------------------------------------------------ random superellipsoids


_SHAPES = [(0.1, 0.1), (0.1, 2.0), (2.0, 0.1), (2.0, 2.0), (0.4, 1.3), (1.6, 0.7)]


@pytest.mark.parametrize("shape", _SHAPES)
def test_superellipsoid_vs_mc(shape):
    rng = np.random.default_rng(int(1000 * shape[0] + 10 * shape[1]))
    sq = Superquadric.create(rng.uniform(0.02, 0.3, 3), shape)
    _assert_matches_mc(sq)


def test_closed_form_equals_general_path():
    """Undeformed: the series path must reproduce the Jaklic closed forms to round-off."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        kind = int(rng.integers(0, 2))
        sq = Superquadric.create(
            rng.uniform(0.01, 0.5, 3), rng.uniform(0.1, 2.0, 2), euler_zyz=rng.uniform(-3, 3, 3),
            centre=rng.normal(size=3), kind=kind,
        )
        a, b = mass_properties(sq, 2.0), closed_form_mass_properties(sq, 2.0)
        np.testing.assert_allclose(a.volume, b.volume, rtol=1e-12)
        np.testing.assert_allclose(a.com, b.com, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(a.inertia, b.inertia, rtol=1e-10, atol=1e-12 * float(jnp.abs(b.inertia).max()))


def test_closed_form_ignores_deformation():
    sq = Superquadric.create([0.1, 0.1, 0.3], [1.0, 1.0], taper=[0.5, 0.5], bend=1.0)
    cf = closed_form_mass_properties(sq, 1.0)
    np.testing.assert_allclose(cf.volume, 4.0 / 3.0 * np.pi * 0.003, rtol=1e-12)
    assert abs(float(volume(sq) / cf.volume) - 1.0) > 0.01


# ------------------------------------------------------- tapered and bent


@pytest.mark.parametrize(
    "shape, taper",
    [((1.0, 1.0), (0.8, -0.5)), ((0.1, 0.1), (-1.0, 1.0)), ((2.0, 0.3), (1.0, 1.0)), ((0.3, 1.8), (-0.6, -0.9))],
)
def test_tapered_vs_mc(shape, taper):
    _assert_matches_mc(Superquadric.create([0.06, 0.09, 0.25], shape, taper=taper))


@pytest.mark.parametrize(
    "shape, bend_over_length",
    [((1.0, 1.0), 3.0), ((0.1, 0.1), 1.5), ((2.0, 0.5), -1.5), ((0.5, 1.8), 1.5)],
)
def test_bent_vs_mc(shape, bend_over_length):
    a3 = 0.2
    _assert_matches_mc(Superquadric.create([0.05, 0.07, a3], shape, bend=bend_over_length * 2 * a3))


@pytest.mark.parametrize(
    "shape, taper, bend",
    [((0.3, 0.6), (0.9, -0.4), 0.6), ((1.5, 0.2), (-1.0, -1.0), -0.6), ((0.1, 1.0), (1.0, 0.5), 0.9)],
)
def test_tapered_bent_vs_mc(shape, taper, bend):
    _assert_matches_mc(Superquadric.create([0.05, 0.06, 0.2], shape, taper=taper, bend=bend))


def _gl_reference(sq: Superquadric, n: int = 24) -> MassProperties:
    """Gauss-Legendre over (r, eta, omega) with jacfwd Jacobians; accurate for e1 = e2 = 1."""
    x, w = np.polynomial.legendre.leggauss(n)
    r, wr = 0.5 * (x + 1), 0.5 * w
    eta, we = 0.5 * np.pi * x, 0.5 * np.pi * w
    om, wo = np.pi * x, np.pi * w
    R, E, O = np.meshgrid(r, eta, om, indexing="ij")
    W = (wr[:, None, None] * we[None, :, None] * wo[None, None, :]).ravel()
    a = sq.scale

    def param(u):
        return u[0] * jnp.stack([a[0] * jnp.cos(u[1]) * jnp.cos(u[2]), a[1] * jnp.cos(u[1]) * jnp.sin(u[2]), a[2] * jnp.sin(u[1])])

    def point_and_det(u):
        f = lambda v: from_canonical(sq, param(v))  # noqa: E731
        return f(u), jnp.abs(jnp.linalg.det(jax.jacfwd(f)(u)))

    p, d = jax.vmap(point_and_det)(jnp.stack([R.ravel(), E.ravel(), O.ravel()], -1))
    dw = d * W
    v = dw.sum()
    com = (dw[:, None] * p).sum(0) / v
    q = p - com
    cov = (dw[:, None, None] * q[:, :, None] * q[:, None, :]).sum(0) / v
    return MassProperties(v, com, v * (jnp.trace(cov) * jnp.eye(3) - cov), v)


def test_deformed_series_equals_quadrature():
    """Sharper than Monte Carlo: a smooth (e1 = e2 = 1) tapered, bent, posed SQ vs dense quadrature."""
    sq = Superquadric.create(
        [0.05, 0.07, 0.2], [1.0, 1.0], taper=[0.7, -0.4], bend=0.5, euler_zyz=[0.4, 1.1, -0.3], centre=[0.1, 0.2, 0.3]
    )
    got, ref = mass_properties(sq, 1.0), _gl_reference(sq)
    np.testing.assert_allclose(got.volume, ref.volume, rtol=1e-9)
    np.testing.assert_allclose(got.com, ref.com, rtol=1e-9)
    np.testing.assert_allclose(got.inertia, ref.inertia, rtol=1e-8, atol=1e-9 * float(jnp.abs(ref.inertia).max()))


def test_bending_preserves_volume_and_bends_com():
    """Bending along the x-centred axis keeps the volume; the com moves towards the bend centre."""
    straight = Superquadric.create([0.05, 0.07, 0.2], [0.5, 0.8], taper=[0.3, 0.2])
    bent = straight.replace(bend=jnp.asarray(0.5))
    np.testing.assert_allclose(volume(bent), volume(straight), rtol=1e-12)
    assert float(mass_properties(bent, 1.0).com[0]) > float(mass_properties(straight, 1.0).com[0]) + 1e-3


# ---------------------------------------------------------- superparaboloids


@pytest.mark.parametrize("shape", [(1.0, 1.0), (0.1, 0.1), (2.0, 2.0), (0.3, 1.5), (1.7, 0.4)])
def test_superparaboloid_vs_mc(shape):
    sq = Superquadric.create([0.08, 0.05, 0.06], shape, kind=SUPERPARABOLOID)
    got = _assert_matches_mc(sq)
    e1 = shape[0]
    np.testing.assert_allclose(got.com, [0, 0, 0.06 * (1 + e1) / (2 + e1)], atol=1e-15)


def test_paraboloid_textbook():
    """e1 = e2 = 1, a1 = a2 = R: z >= h (r/R)^2, V = pi R^2 h / 2, com 2h/3, Izz = m R^2 / 3."""
    rr, h = 0.05, 0.04
    got = mass_properties(Superquadric.create([rr, rr, h], [1.0, 1.0], kind=SUPERPARABOLOID), 1.0)
    v = np.pi * rr**2 * h / 2
    np.testing.assert_allclose(got.volume, v, rtol=1e-12)
    np.testing.assert_allclose(got.com[2], 2 * h / 3, rtol=1e-12)
    np.testing.assert_allclose(got.inertia[2, 2], v * rr**2 / 3, rtol=1e-12)
    # Ixx about the com: m (R^2/6 + h^2/18)
    np.testing.assert_allclose(got.inertia[0, 0], v * (rr**2 / 6 + h**2 / 18), rtol=1e-12)


def test_superparaboloid_ignores_taper_bend():
    sq = Superquadric.create([0.08, 0.05, 0.06], [0.5, 0.5], kind=SUPERPARABOLOID)
    a = mass_properties(sq, 1.0)
    b = mass_properties(sq.replace(taper=jnp.array([0.5, -0.5]), bend=jnp.asarray(0.3)), 1.0)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=1e-14)


# --------------------------------------------------------------- pose


def test_posed_vs_mc():
    sq = Superquadric.create(
        [0.04, 0.07, 0.2], [0.6, 1.4], euler_zyz=[0.7, 1.2, -2.0], centre=[0.3, -0.1, 0.5], taper=[0.4, 0.2], bend=0.7
    )
    got = _assert_matches_mc(sq)
    local = mass_properties(sq.replace(euler_zyz=jnp.zeros(3), centre=jnp.zeros(3)), DENSITY)
    r = sq.rotation
    np.testing.assert_allclose(got.com, r @ local.com + sq.centre, rtol=1e-12)
    np.testing.assert_allclose(got.inertia, r @ local.inertia @ r.T, rtol=1e-10, atol=1e-16)


def test_posed_superparaboloid_vs_mc():
    sq = Superquadric.create(
        [0.06, 0.05, 0.03], [0.4, 1.0], euler_zyz=[-0.5, 2.5, 0.9], centre=[-0.2, 0.1, 0.05], kind=SUPERPARABOLOID
    )
    _assert_matches_mc(sq)


# ----------------------------------------------------------------- tools


def _hammer():
    grasp = Superquadric.create([0.015, 0.02, 0.15], [0.3, 1.0], taper=[0.2, 0.1])
    action = Superquadric.create(
        [0.02, 0.025, 0.06], [0.2, 0.4], euler_zyz=[0.3, np.pi / 2, 0.2], centre=[0.01, 0.0, 0.17], bend=0.4
    )
    return grasp, action


def test_tool_vs_mc():
    grasp, action = _hammer()
    mass = 0.6
    got = tool_mass_properties(grasp, action, mass)
    ref = monte_carlo_mass_properties((grasp, action), mass, MC_KEY, n=MC_N)
    np.testing.assert_allclose(got.mass, mass)
    np.testing.assert_allclose(got.volume, volume(grasp) + volume(action), rtol=1e-12)
    assert abs(float(got.volume / ref.volume) - 1) < TOL
    assert float(jnp.linalg.norm(got.com - ref.com)) / 0.17 < TOL
    assert _rel_fro(got.inertia, ref.inertia) < TOL
    # the mass is shared by volume
    pg, pa = mass_properties(grasp, 1.0), mass_properties(action, 1.0)
    np.testing.assert_allclose(got.com, (pg.volume * pg.com + pa.volume * pa.com) / (pg.volume + pa.volume), rtol=1e-12)


def test_tool_single_part_counts_once():
    grasp, _ = _hammer()
    mass = 0.3
    want = mass_properties(grasp, mass / volume(grasp))
    for flag in (True, jnp.asarray(True)):
        got = tool_mass_properties(grasp, grasp, mass, single_part=flag)
        np.testing.assert_allclose(got.mass, mass)
        np.testing.assert_allclose(got.volume, want.volume, rtol=1e-12)
        np.testing.assert_allclose(got.com, want.com, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got.inertia, want.inertia, rtol=1e-12, atol=1e-16)
    # without the flag the same SQ counts twice: same com and per-mass inertia, double volume
    twice = tool_mass_properties(grasp, grasp, mass)
    np.testing.assert_allclose(twice.volume, 2 * want.volume, rtol=1e-12)
    np.testing.assert_allclose(twice.inertia, want.inertia, rtol=1e-10)


def _move(sq: Superquadric, r: jax.Array, t: jax.Array) -> Superquadric:
    return sq.replace(euler_zyz=matrix_to_euler_zyz(r @ sq.rotation), centre=r @ sq.centre + t)


def test_tool_rigid_motion_invariance():
    grasp, action = _hammer()
    base = tool_mass_properties(grasp, action, 0.6)
    eig0 = np.linalg.eigvalsh(np.asarray(base.inertia))
    rng = np.random.default_rng(5)
    for _ in range(3):
        r = euler_zyz_to_matrix(jnp.asarray(rng.uniform(-np.pi, np.pi, 3)))
        t = jnp.asarray(rng.normal(size=3))
        moved = tool_mass_properties(_move(grasp, r, t), _move(action, r, t), 0.6)
        np.testing.assert_allclose(np.linalg.eigvalsh(np.asarray(moved.inertia)), eig0, rtol=1e-10)
        np.testing.assert_allclose(moved.com, r @ base.com + t, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(moved.inertia, r @ base.inertia @ r.T, rtol=1e-9, atol=1e-14)


# ------------------------------------------------------ autodiff and batching


def _trace_inertia(params, sq):
    scale, shape, taper, bend = params
    s = sq.replace(scale=scale, shape=shape, taper=taper, bend=bend)
    return jnp.trace(_mass.mass_properties(s, DENSITY).inertia)


_trace_inertia_j = jax.jit(_trace_inertia)
_grad_trace_inertia = jax.jit(jax.grad(_trace_inertia))


@pytest.mark.parametrize(
    "sq",
    [
        Superquadric.create([0.05, 0.07, 0.2], [0.1, 2.0]),
        Superquadric.create([0.05, 0.07, 0.2], [1.3, 0.4], taper=[0.5, -0.2], bend=0.8),
        Superquadric.create([0.05, 0.07, 0.2], [0.7, 0.7], kind=SUPERPARABOLOID),
    ],
)
def test_grad_inertia_trace(sq):
    params = (sq.scale, sq.shape, sq.taper, sq.bend)
    grads = _grad_trace_inertia(params, sq)
    for g in grads:
        assert bool(jnp.all(jnp.isfinite(g)))
    # against central finite differences for scale and shape
    h = 1e-6
    f0 = abs(float(_trace_inertia_j(params, sq)))
    for i in range(2):
        for j in range(params[i].shape[0]):
            hi, lo = list(params), list(params)
            hi[i] = params[i].at[j].add(h)
            lo[i] = params[i].at[j].add(-h)
            fd = (_trace_inertia_j(tuple(hi), sq) - _trace_inertia_j(tuple(lo), sq)) / (2 * h)
            np.testing.assert_allclose(grads[i][j], fd, rtol=1e-5, atol=1e-9 * f0)


def test_grad_wrt_taper_and_bend_at_zero():
    """Derivatives w.r.t. tapering and curvature at 0 are those of the deformed formula."""
    sq = Superquadric.create([0.05, 0.07, 0.2], [0.8, 0.6])

    def com_z(taper):
        return mass_properties(sq.replace(taper=taper), 1.0).com[2]

    g = jax.grad(com_z)(jnp.zeros(2))
    assert bool(jnp.all(g > 0))  # widening the top moves the com up

    def com_x(bend_radius):
        return mass_properties(sq.replace(bend=bend_radius), 1.0).com[0]

    assert bool(jnp.isfinite(jax.grad(com_x)(jnp.asarray(0.0))))


def test_vmap_batch():
    rng = np.random.default_rng(9)
    sqs = [
        Superquadric.create(rng.uniform(0.02, 0.2, 3), rng.uniform(0.1, 2, 2), taper=rng.uniform(-1, 1, 2),
                            bend=float(rng.choice([0.0, 0.7, -0.9])), kind=int(k))
        for k in (0, 1, 0, 0, 1)
    ]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *sqs)
    out = jax.jit(jax.vmap(_mass.mass_properties, (0, None)))(batch, DENSITY)
    assert out.mass.shape == (5,) and out.com.shape == (5, 3) and out.inertia.shape == (5, 3, 3)
    for i, sq in enumerate(sqs):
        one = mass_properties(sq, DENSITY)
        np.testing.assert_allclose(out.inertia[i], one.inertia, rtol=1e-10, atol=1e-16)
        np.testing.assert_allclose(out.com[i], one.com, rtol=1e-10, atol=1e-15)
