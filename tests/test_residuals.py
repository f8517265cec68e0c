"""The fit's per-point residuals and their closed-form Jacobians (ptool_jax._residuals)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ptool_jax as pt
from ptool_jax import _fit as F
from ptool_jax import _residuals as RS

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


def test_paraboloid_jacobian_equals_forward_mode():
    for seed in range(3):
        x, R0 = _params(seed, "paraboloid"), _frame(seed)
        qT = jnp.asarray(np.random.default_rng(20 + seed).normal(0, 0.6, (3, 200)))
        free = F._FREE["paraboloid"]
        idx = np.flatnonzero(free)
        r, J = RS.paraboloid_jacobian(x, R0, qT, free)
        ref = jax.jacfwd(lambda xf: RS.paraboloid_residuals(x.at[idx].set(xf), R0, qT))(x[idx])
        np.testing.assert_allclose(r, RS.paraboloid_residuals(x, R0, qT), rtol=1e-12, atol=1e-14)
        p = np.asarray(RS.local_points(x, R0, qT))
        assert (p[2] > np.exp(x[2])).any() and (p[2] < np.exp(x[2])).any()  # the rim term's both sides
        np.testing.assert_allclose(J.T, ref, rtol=1e-8, atol=1e-10 * float(jnp.max(jnp.abs(ref))))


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
            r = RS.paraboloid_residuals(x, R0, qT, rim=False)
            assert float(jnp.max(jnp.abs(r))) < 1e-6
            continue
        far = RS.ellipsoid_residuals(x, R0, 1.5 * qT, variant, "radial")
        assert float(jnp.median(jnp.abs(far))) > 1e-2  # (not zero everywhere)
        for cost in ("solina", "radial"):
            r = RS.ellipsoid_residuals(x, R0, qT, variant, cost)
            assert float(jnp.max(jnp.abs(r))) < 1e-6, cost
