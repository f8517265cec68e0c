"""Loop carries that start batched under ``jax.vmap``."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def tie(tree, anchor: jax.Array):
    """``tree`` (arrays or scalars) with the same values, each leaf computed from the scalar
    ``anchor`` (never changed by it, NaN included; a zero may lose its sign).

    For the initial carry of ``lax.scan``: under ``vmap`` a carry that starts as a constant
    is unbatched, and the scan's batching rule traces the loop body again once the carry
    turns out batched, at every level of nested loops and vmaps. A carry tied to batched
    data is batched from the first pass (tracing a block of 4 fits: 12.3 -> 7.6 s, measured).
    """
    zero = jnp.where(anchor == anchor, 0, 0)
    return jax.tree.map(lambda v: jnp.asarray(v) + zero.astype(jnp.asarray(v).dtype), tree)
