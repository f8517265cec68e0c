"""Superquadric geometry: rotations, deformations, inside-outside, sampling, meshing."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree

import ptool_jax as pt
from conftest import random_sq
from ptool_jax._deform import bend, taper, unbend, untaper

KINDS = ["plain", "tapered", "bent", "paraboloid"]
F_on_surface = jax.jit(jax.vmap(pt.inside_outside, (None, 0)))
grad_F = jax.jit(jax.vmap(jax.grad(pt.inside_outside, argnums=1), (None, 0)))


def test_euler_round_trip_including_gimbal_poles():
    rng = np.random.default_rng(0)
    angles = np.concatenate([rng.uniform(-np.pi, np.pi, (50, 3)), [[0.3, 0.0, 1.2], [0.3, np.pi, -2.0]]])
    for a in angles:
        R = pt.euler_zyz_to_matrix(jnp.asarray(a))
        R2 = pt.euler_zyz_to_matrix(pt.matrix_to_euler_zyz(R))
        np.testing.assert_allclose(R2, R, atol=1e-12)
        assert 0.0 <= float(pt.matrix_to_euler_zyz(R)[1]) <= np.pi


@pytest.mark.parametrize("kappa", [0.0, 1e-9, 2.5, -4.0])
def test_bend_and_taper_inverses_are_exact(kappa):
    rng = np.random.default_rng(1)
    pts = jnp.asarray(rng.uniform(-0.1, 0.1, (200, 3)))
    tp, a3 = jnp.array([0.7, -0.5]), 0.1
    fwd = jax.vmap(lambda p: bend(taper(p, tp, a3), kappa))(pts)
    back = jax.vmap(lambda p: untaper(unbend(p, kappa), tp, a3))(fwd)
    np.testing.assert_allclose(back, pts, atol=1e-12)


def test_bend_preserves_arc_length_of_the_axis():
    kappa, z = 3.0, jnp.linspace(-0.3, 0.3, 101)
    axis = jax.vmap(lambda t: bend(jnp.stack([0.0, 0.0, t]), kappa))(z)
    arc = jnp.sum(jnp.linalg.norm(jnp.diff(axis, axis=0), axis=1))
    np.testing.assert_allclose(arc, 0.6, rtol=1e-4)
    # the axis lies on the circle of radius 1/kappa centred at (1/kappa, 0, 0)
    np.testing.assert_allclose(jnp.linalg.norm(axis - jnp.array([1 / kappa, 0, 0]), axis=1), 1 / kappa, rtol=1e-10)


def test_unbend_gradient_is_finite_and_right_at_zero_curvature():
    p = jnp.array([0.02, -0.01, 0.05])
    g = jax.jacfwd(lambda k: unbend(p, k))(0.0)
    fd = (unbend(p, 1e-6) - unbend(p, -1e-6)) / 2e-6
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g, fd, atol=1e-7)


def test_inside_outside_known_values():
    sphere = pt.Superquadric.create([1.0, 1.0, 1.0])
    assert float(pt.inside_outside(sphere, jnp.array([0.0, 0.0, 0.0]))) == pytest.approx(0.0, abs=1e-12)
    assert float(pt.inside_outside(sphere, jnp.array([0.0, 0.0, 0.5]))) == pytest.approx(0.25)
    assert float(pt.inside_outside(sphere, jnp.array([2.0, 0.0, 0.0]))) == pytest.approx(4.0)
    # on the z axis of a very box-like section the value must still be exact (no epsilon lift)
    sq = pt.Superquadric.create([1.0, 1.0, 1.0], [2.0, 0.1])
    assert float(pt.inside_outside(sq, jnp.array([0.0, 0.0, 0.8]))) == pytest.approx(0.8)
    par = pt.Superquadric.create([1.0, 1.0, 2.0], kind=pt.SUPERPARABOLOID)
    assert float(pt.inside_outside(par, jnp.array([0.5, 0.0, 0.5]))) == pytest.approx(0.0, abs=1e-12)
    assert float(pt.inside_outside(par, jnp.array([0.0, 0.0, 1.0]))) < 0.0


@pytest.mark.parametrize("kind", KINDS)
def test_samples_lie_on_the_surface_with_exact_normals(kind):
    rng = np.random.default_rng(2)
    for i in range(5):
        sq = random_sq(rng, kind)
        s = pt.sample_surface(sq, jax.random.key(i), 800)
        target = 0.0 if kind == "paraboloid" else 1.0
        np.testing.assert_allclose(F_on_surface(sq, s.points), target, atol=1e-6)
        g = grad_F(sq, s.points)
        g = g / jnp.linalg.norm(g, axis=1, keepdims=True)
        cos = np.asarray(jnp.sum(g * s.normals, axis=1))
        assert np.all(cos > 1.0 - 1e-5), f"worst normal cos {cos.min()}"


def test_paraboloid_closed_form_gradient_equals_autodiff():
    from ptool_jax._superquadric import inside_outside_canonical, paraboloid_value_and_grad

    rng = np.random.default_rng(5)
    auto = jax.value_and_grad(lambda q, a, e: inside_outside_canonical(q, a, e, pt.SUPERPARABOLOID))
    for i in range(100):
        q = rng.normal(size=3) * 0.1
        if i % 10 == 0:
            q[i % 20 // 10] = 0.0  # on a coordinate plane (the |x|^p terms' kinks)
        a, e = rng.uniform(0.02, 0.1, 3), rng.uniform(0.2, 1.9, 2)
        F, g = paraboloid_value_and_grad(jnp.asarray(q), jnp.asarray(a), jnp.asarray(e))
        F2, g2 = auto(jnp.asarray(q), jnp.asarray(a), jnp.asarray(e))
        assert float(F) == pytest.approx(float(F2), rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(g, g2, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_variant_point_sampler_gives_the_general_samplers_points(kind):
    from ptool_jax._sampling import _sample_points

    rng = np.random.default_rng(6)
    for i in range(3):
        sq = random_sq(rng, kind)
        general = pt.sample_surface(sq, jax.random.key(i), 400, (24, 48)).points
        np.testing.assert_allclose(_sample_points(sq, jax.random.key(i), 400, (24, 48), kind), general, atol=1e-12)


@pytest.mark.parametrize("shape", [(1.0, 1.0), (0.1, 0.1), (1.9, 1.9), (0.3, 1.5)])
def test_sampling_is_close_to_uniform(shape):
    sq = pt.Superquadric.create([0.05, 0.08, 0.03], shape)
    pts = np.asarray(pt.sample_surface(sq, jax.random.key(0), 3000).points)
    d = cKDTree(pts).query(pts, k=2)[0][:, 1]
    cov = d.std() / d.mean()
    # i.i.d. uniform points on a surface give a CoV of about 0.52; stratified sampling less
    assert cov < 0.45, cov


def test_sampling_density_matches_area_on_a_box():
    # a near-box: its six faces have areas proportional to the products of the half-sizes
    a = np.array([0.01, 0.02, 0.04])
    sq = pt.Superquadric.create(a, [0.1, 0.1])
    pts = np.asarray(pt.sample_surface(sq, jax.random.key(3), 20000).points)
    axis = np.argmax(np.abs(pts) / a, axis=1)
    frac = np.bincount(axis, minlength=3) / len(pts)
    area = np.array([a[1] * a[2], a[0] * a[2], a[0] * a[1]])
    np.testing.assert_allclose(frac, area / area.sum(), atol=0.02)


def test_mesh_is_closed_and_outward_for_a_sphere():
    import trimesh

    sq = pt.Superquadric.create([0.1, 0.1, 0.1])
    v, f, n = pt.surface_mesh(sq, 32, 64)
    m = trimesh.Trimesh(v, f, process=True)
    assert m.is_watertight
    np.testing.assert_allclose(m.volume, 4 / 3 * np.pi * 0.1**3, rtol=0.02)  # positive: outward winding
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.1, rtol=1e-6)


def test_sampling_is_batched_with_vmap_and_differentiable():
    rng = np.random.default_rng(4)
    sqs = pt._superquadric.stack([random_sq(rng, k) for k in KINDS])
    out = jax.vmap(pt.sample_surface, (0, None, None))(sqs, jax.random.key(0), 100)
    assert out.points.shape == (4, 100, 3)
    g = jax.grad(lambda s: jnp.sum(pt.sample_surface(s, jax.random.key(0), 50).points[:, 2]), allow_int=True)(
        pt.Superquadric.create([0.1, 0.1, 0.2], centre=[0, 0, 1.0]))
    assert np.isfinite(np.asarray(g.scale)).all()
    assert float(g.centre[2]) == pytest.approx(50.0)
