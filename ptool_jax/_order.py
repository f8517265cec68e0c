"""Order statistics of masked vectors without a full sort.

XLA's CPU sort is a comparator sort: 146 us for 1000 floats, 35 us for 300 (one core,
measured 2026-12-18), and a fit took about 40 of them per cloud (medians of the LM stages,
trimmed costs, the PCA box's quantiles). ``lax.top_k`` selects the same elements exactly
for a fraction of that (3.7 us for the 21 smallest of 1000, 12 us for the 151 smallest of
300), so every function here returns what its sort-based definition would, from the
smallest ``k`` values alone, ``k`` a static bound on the index asked for.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["smallest", "masked_quantile", "weighted_median", "valid_first"]


def smallest(v: jax.Array, k: int) -> jax.Array:
    """The ``k`` (static) smallest entries of ``v`` ``(M,)``, ascending: ``jnp.sort(v)[:k]``."""
    return -jax.lax.top_k(-v, min(k, v.shape[-1]))[0]


def _index(q: float, n: jax.Array, size: int) -> jax.Array:
    """The rank ``round(q (n - 1))``, clipped to ``[0, size - 1]``, of the ``q`` quantile of ``n`` values."""
    return jnp.clip(jnp.round(q * (n - 1)).astype(jnp.int32), 0, size - 1)


def masked_quantile(v: jax.Array, valid: jax.Array, q: float) -> jax.Array:
    """The ``q`` quantile (static, in [0, 1]) of ``v`` ``(M,)`` over the entries where ``valid``:
    ``sort(valid values)[round(q (n - 1))]`` with ``n`` of them, inf when there are none.

    Only the smaller side is selected: the ``round(q (M - 1)) + 2`` smallest for ``q <= 0.5``,
    else as many largest (the rank ``n - 1 - round(q (n - 1))`` from the top grows with ``n``)."""
    M = v.shape[-1]
    n = jnp.sum(valid)
    if q <= 0.5:
        low = smallest(jnp.where(valid, v, jnp.inf), round(q * (M - 1)) + 2)
        return low[jnp.minimum(_index(q, n, M), low.shape[0] - 1)]
    high = jax.lax.top_k(jnp.where(valid, v, -jnp.inf), min((M - 1) - round(q * (M - 1)) + 2, M))[0]
    j = jnp.clip(n - 1 - _index(q, n, M), 0, high.shape[0] - 1)
    return jnp.where(n > 0, high[j], jnp.inf)


def weighted_median(v: jax.Array, w: jax.Array) -> jax.Array:
    """Median of ``v`` ``(M,)`` over entries with weight > 0 (weights as a mask; the lower
    middle one of an even count; inf if none)."""
    low = smallest(jnp.where(w > 0, v, jnp.inf), (v.shape[-1] - 1) // 2 + 1)
    return low[jnp.maximum((jnp.sum(w > 0) - 1) // 2, 0)]


def valid_first(mask: jax.Array) -> jax.Array:
    """``(N,)`` int32 indices that list the entries with ``mask > 0`` first, then the others, each
    in their original order: ``jnp.argsort(mask <= 0, stable=True)``, by counting instead of sorting."""
    valid = mask > 0
    before = jnp.cumsum(valid) - 1
    pos = jnp.where(valid, before, before[-1] + jnp.cumsum(~valid))
    return jnp.zeros(mask.shape[0], jnp.int32).at[pos].set(jnp.arange(mask.shape[0], dtype=jnp.int32))
