"""The fit's per-point residuals and their closed-form Jacobians (ptool_jax._residuals)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ptool_jax as pt
from ptool_jax import _fit as F
from ptool_jax import _residuals as RS
from ptool_jax._superquadric import paraboloid_value_and_grad

CASES = [(v, c) for v in RS.VARIANTS for c in ("solina", "radial")]


def _params(seed: int, variant: str) -> jnp.ndarray:
    """Random solver parameters (float64) with the variant's deformation switched on."""
    rng = np.random.default_rng(seed)
    x = np.zeros(14)
    x[0:3] = np.log(rng.uniform(0.3, 1.0, 3))
    x[3:5] = rng.uniform(0.3, 1.7, 2)
    x[5:8] = rng.normal(0, 0.7, 3)
    x[8:11] = rng.normal(0, 0.1, 3)
    if variant == "tapered":
        x[11:13] = rng.uniform(-0.5, 0.5, 2)
    if variant == "bent":
        x[13] = rng.uniform(0.3, 0.8) * rng.choice([-1, 1])
    return jnp.asarray(x)


def _frame(seed: int) -> jnp.ndarray:
    return jnp.asarray(F._PERMS[seed % 3])


@pytest.mark.parametrize("variant,cost", CASES)
def test_ellipsoid_jacobian_equals_forward_mode(variant, cost):
    """The closed-form Jacobian is jax.jacfwd of the residual, column by column."""
    for seed in range(3):
        x, R0 = _params(seed, variant), _frame(seed)
        qT = jnp.asarray(np.random.default_rng(10 + seed).normal(0, 0.6, (3, 200)))
        free = F._FREE[variant]
        idx = np.flatnonzero(free)
        r, J = RS.ellipsoid_jacobian(x, R0, qT, free, variant, cost)
        ref = jax.jacfwd(lambda xf: RS.ellipsoid_residuals(x.at[idx].set(xf), R0, qT, variant, cost))(x[idx])
        np.testing.assert_allclose(r, RS.ellipsoid_residuals(x, R0, qT, variant, cost), rtol=1e-12, atol=1e-14)
        assert J.shape == (len(idx), 200)
        np.testing.assert_allclose(J.T, ref, rtol=1e-8, atol=1e-10 * float(jnp.max(jnp.abs(ref))))


@pytest.mark.parametrize("distance", RS.PARABOLOID_DISTANCES)
def test_paraboloid_jacobian_equals_forward_mode(distance):
    """The closed-form Jacobians of both superparaboloid residuals (the Sampson distance; the
    profile distance, whose foot point the forward mode holds fixed as the closed form does).
    The foot point's last Newton step is kept or not by comparing two nearly equal distances,
    which rounding can decide differently in the two programs: the profile distance's columns
    agree to 1e-6 rather than 1e-8."""
    for seed in range(3):
        x, R0 = _params(seed, "paraboloid"), _frame(seed)
        qT = jnp.asarray(np.random.default_rng(20 + seed).normal(0, 0.6, (3, 200)))
        free = F._FREE["paraboloid"]
        idx = np.flatnonzero(free)
        r, J = RS.paraboloid_jacobian(x, R0, qT, free, distance)
        ref = jax.jacfwd(lambda xf: RS.paraboloid_residuals(x.at[idx].set(xf), R0, qT, distance=distance))(x[idx])
        np.testing.assert_allclose(r, RS.paraboloid_residuals(x, R0, qT, distance=distance), rtol=1e-12, atol=1e-14)
        p = np.asarray(RS.local_points(x, R0, qT))
        assert (p[2] > np.exp(x[2])).any() and (p[2] < np.exp(x[2])).any()  # the rim term's both sides
        tol = 1e-8 if distance == "sampson" else 1e-6
        np.testing.assert_allclose(J.T, ref, rtol=tol, atol=tol * 1e-2 * float(jnp.max(jnp.abs(ref))))


def test_a_parameter_the_variant_does_not_have_is_refused():
    x, R0 = _params(0, "plain"), _frame(0)
    with pytest.raises(ValueError, match="free parameters"):
        RS.ellipsoid_jacobian(x, R0, jnp.zeros((3, 5)), F._FREE["bent"], "plain")


@pytest.mark.parametrize("variant", [*RS.VARIANTS, "paraboloid"])
def test_residuals_vanish_on_the_surface_the_parameters_describe(variant):
    """Points sampled on the Superquadric that the solver's parameters stand for (the same
    conversion the fit returns its result by) have zero residual under every cost: the
    parameter layout, the pose and the deformations agree with the geometry."""
    kind = pt.SUPERPARABOLOID if variant == "paraboloid" else pt.SUPERELLIPSOID
    for seed in range(2):
        x, R0 = _params(seed, variant), _frame(seed)
        sq = F._to_sq(x, R0, kind, jnp.eye(3), jnp.zeros(3), jnp.asarray(1.0))
        qT = jnp.asarray(pt.sample_surface(sq, pt.random_key(seed), 400).points).T
        if variant == "paraboloid":
            for distance in RS.PARABOLOID_DISTANCES:
                r = RS.paraboloid_residuals(x, R0, qT, rim=False, distance=distance)
                assert float(jnp.max(jnp.abs(r))) < 1e-6, distance
            continue
        far = RS.ellipsoid_residuals(x, R0, 1.5 * qT, variant, "radial")
        assert float(jnp.median(jnp.abs(far))) > 1e-2  # (not zero everywhere)
        for cost in ("solina", "radial"):
            r = RS.ellipsoid_residuals(x, R0, qT, variant, cost)
            assert float(jnp.max(jnp.abs(r))) < 1e-6, cost


def _bowl_surface(a, e1, e2, n_u=600, n_t=720):
    """A dense grid ``(n_u n_t, 3)`` of a superparaboloid's local surface, rim included."""
    u, t = np.meshgrid(np.linspace(0.0, 1.0, n_u), np.linspace(0.0, 2 * np.pi, n_t, endpoint=False))
    c, s = np.cos(t), np.sin(t)
    xy = u * (np.abs(c) ** e2) * np.sign(c) * a[0], u * (np.abs(s) ** e2) * np.sign(s) * a[1]
    return np.stack([xy[0].ravel(), xy[1].ravel(), (a[2] * u ** (2.0 / e1)).ravel()], 1)


@pytest.mark.parametrize("e1", [0.4, 1.0, 1.7])
def test_profile_distance_is_the_euclidean_distance_to_a_round_bowl(e1):
    """On a bowl with a circular cross-section (a1 = a2, e2 = 1) the nearest surface point lies
    in the point's vertical half-plane, so near the surface (noise up to a quarter of the bowl's
    depth) the profile distance is the Euclidean distance to it, rim included (checked against
    a dense grid of the surface). Every foot point is a point of the surface, so on any
    cross-section and at any distance it is an upper bound of the Euclidean distance. Its
    sign is the inside-outside function's (negative inside the bowl)."""
    rng = np.random.default_rng(3)
    for a, e2 in (([0.6, 0.6, 0.5], 1.0), ([0.7, 0.4, 0.5], 0.5), ([0.5, 0.6, 0.4], 1.6)):
        x = jnp.zeros(14).at[0:3].set(jnp.log(jnp.asarray(a))).at[3:5].set(jnp.asarray([e1, e2]))
        surf = _bowl_surface(np.asarray(a), e1, e2)
        near = surf[rng.integers(len(surf), size=150)] + rng.uniform(-0.1, 0.1, (150, 3))
        q = np.concatenate([near, rng.uniform(-0.7, 0.7, (50, 3)) + [0, 0, 0.5]])  # and anywhere
        r = np.asarray(RS.paraboloid_residuals(x, jnp.eye(3), jnp.asarray(q.T), distance="profile"))
        true = np.array([np.sqrt(np.min(np.sum((surf - p) ** 2, 1))) for p in q])
        grid = 2 * np.pi * max(a) / 720  # the grid's spacing bounds its own error
        assert np.all(np.abs(r) >= true - grid)
        if e2 == 1.0 and a[0] == a[1]:
            np.testing.assert_allclose(np.abs(r[:150]), true[:150], atol=grid)
        else:
            assert np.median(np.abs(r[:150]) - true[:150]) < 0.01
        Fv, _ = paraboloid_value_and_grad(jnp.asarray(q.T), jnp.asarray(a), jnp.asarray([e1, e2]))
        clear = np.abs(r) > 2 * grid
        np.testing.assert_array_equal(np.sign(r[clear]), np.sign(np.asarray(Fv)[clear]))
