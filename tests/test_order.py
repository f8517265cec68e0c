"""The top-k order statistics equal their sort-based definitions exactly."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ptool_jax._order import masked_quantile, smallest, valid_first, weighted_median


#: cloud sizes of the cases: the smallest, odd and even, around a power of two, and the fit's
#: 1000 points and beyond (each size compiles its own programs: 40 random sizes took 2 min)
SIZES = (1, 2, 3, 5, 64, 255, 256, 301, 1000, 1099)


def _cases(n_cases: int = 40):
    rng = np.random.default_rng(7)
    for _ in range(n_cases):
        M = int(rng.choice(SIZES))
        # rounded values give ties; masks from empty to full
        v = np.round(rng.normal(size=M), int(rng.integers(0, 3))).astype(np.float32)
        valid = rng.random(M) < rng.choice([0.0, 0.05, 0.5, 0.95, 1.0])
        yield jnp.asarray(v), jnp.asarray(valid)


@pytest.mark.parametrize("q", [0.0, 0.02, 0.3, 0.5, 0.7, 0.98, 1.0])
def test_masked_quantile_equals_the_sorted_definition(q):
    for v, valid in _cases():
        n = int(valid.sum())
        s = np.sort(np.where(valid, v, np.inf))
        expected = s[int(np.clip(np.round(q * (n - 1)), 0, len(s) - 1))]
        assert float(masked_quantile(v, valid, q)) == expected


def test_weighted_median_smallest_and_valid_first_equal_their_definitions():
    for v, valid in _cases():
        w = valid.astype(jnp.float32)
        n = int(valid.sum())
        s = np.sort(np.where(valid, v, np.inf))
        assert float(weighted_median(v, w)) == s[max((n - 1) // 2, 0)]
        k = max(1, len(v) // 3)
        np.testing.assert_array_equal(np.asarray(smallest(v, k)), np.sort(np.asarray(v))[:k])
        np.testing.assert_array_equal(np.asarray(valid_first(w)), np.argsort(~np.asarray(valid), kind="stable"))


def test_order_statistics_batch_under_vmap():
    rng = np.random.default_rng(3)
    v = jnp.asarray(rng.normal(size=(5, 301)), jnp.float32)
    w = jnp.asarray(rng.random((5, 301)) < 0.6, jnp.float32)
    got = jax.jit(jax.vmap(weighted_median))(v, w)
    for b in range(5):
        assert float(got[b]) == float(weighted_median(v[b], w[b]))
