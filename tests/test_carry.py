"""Loop carries tied to batched data: values unchanged, and vmap batches each loop body once."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax._src.interpreters import batching

from ptool_jax._carry import tie
from ptool_jax._lm import lm_minimise


def test_tie_keeps_values_and_dtypes_even_with_a_nan_anchor():
    tree = (jnp.asarray(jnp.inf, jnp.float32), jnp.asarray(1e-3, jnp.float32), jnp.zeros(4, jnp.int32),
            jnp.arange(3.0, dtype=jnp.float64))
    for anchor in (jnp.asarray(2.5), jnp.asarray(jnp.nan), jnp.asarray(-jnp.inf)):
        out = tie(tree, anchor)
        for a, b in zip(tree, out):
            assert a.dtype == b.dtype and a.shape == b.shape
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _line_fit(x0, t, y):
    """LM on the residuals of a straight line ``y = x0 t + x1``: a linear least-squares problem."""
    big = jnp.full(2, 1e3)
    return lm_minimise(lambda x: x[0] * t + x[1] - y, x0, -big, big, np.ones(2), jnp.ones_like(t),
                       n_stages=2, n_inner=8, robust=False).x


def test_vmapped_lm_batches_each_loop_body_once_and_solves_every_problem(monkeypatch):
    """Under vmap, the LM's two nested scans (stages, iterations) get every carry batched from
    the start, so lax.scan's batching rule runs once per scan (a constant start made it trace
    the bodies again: ~40% of the fit's trace time)."""
    seen = []
    rule = batching.fancy_primitive_batchers[lax.scan_p]

    def recording(axis_data, args, dims, *, num_consts, num_carry, **kw):
        seen.append(all(d is not None for d in dims[num_consts:num_consts + num_carry]))
        return rule(axis_data, args, dims, num_consts=num_consts, num_carry=num_carry, **kw)

    monkeypatch.setitem(batching.fancy_primitive_batchers, lax.scan_p, recording)
    rng = np.random.default_rng(0)
    t = jnp.asarray(np.linspace(-1.0, 1.0, 20))
    Y = jnp.asarray(rng.normal(size=(5, 20)) + 3.0 * np.asarray(t)[None] - 1.0)
    X0 = jnp.asarray(rng.normal(size=(5, 2)))
    got = jax.jit(jax.vmap(_line_fit, (0, None, 0)))(X0, t, Y)
    assert seen == [True, True]
    A = np.stack([np.asarray(t), np.ones(20)], 1)
    for i in range(5):
        want = np.linalg.lstsq(A, np.asarray(Y[i]), rcond=None)[0]
        np.testing.assert_allclose(np.asarray(got[i]), want, rtol=1e-6, atol=1e-9)
