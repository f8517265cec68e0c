"""A small bounded Levenberg-Marquardt solver with robust (Cauchy) reweighting.

Written for one problem and lifted with ``jax.vmap`` (many clouds, many starts,
many sub-fits in one compiled call). Fixed iteration counts, no data-dependent
control flow, so every problem in a batch costs the same and nothing recompiles.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._carry import tie
from ._order import weighted_median as _weighted_median

__all__ = ["LMState", "lm_minimise"]


class LMState(NamedTuple):
    x: jax.Array  # (P,) parameters
    cost: jax.Array  # () robust cost at x under the current scale
    lam: jax.Array  # () damping
    scale: jax.Array  # () Cauchy scale (inf = plain least squares)
    r: jax.Array  # (M,) residuals at x
    Jt: jax.Array  # (F, M) their Jacobian at x, transposed, over the free parameters


def _robust_cost(r: jax.Array, w: jax.Array, c: jax.Array) -> jax.Array:
    c2 = c * c
    return jnp.sum(w * jnp.where(jnp.isinf(c), r * r, c2 * jnp.log1p(r * r / jnp.where(jnp.isinf(c), 1.0, c2))))


def lm_minimise(
    residual_fn: Callable[[jax.Array], jax.Array],
    x0: jax.Array,
    lower: jax.Array,
    upper: jax.Array,
    free: np.ndarray,
    weights: jax.Array,
    n_stages: int = 4,
    n_inner: int = 10,
    robust: bool = True,
    robust_from: int = 1,
    project: Callable[[jax.Array], jax.Array] | None = None,
    jacobian_fn: Callable[[jax.Array], tuple[jax.Array, jax.Array]] | None = None,
) -> LMState:
    """Minimise ``sum_i weights_i * rho(residual_fn(x)_i)`` within box bounds.

    Args:
      residual_fn: ``x (P,) -> r (M,)``.
      x0, lower, upper: ``(P,)`` start and bounds.
      free: ``(P,)`` static (NumPy) mask, 1 for optimised parameters, 0 for frozen ones.
        Only the free parameters are differentiated (forward mode, one tangent each) and
        solved for, so freezing parameters makes every iteration cheaper.
      weights: ``(M,)`` per-residual weights (0 masks padded points).
      n_stages, n_inner: ``n_stages`` stages of ``n_inner`` LM iterations. Stages
        before ``robust_from`` are plain least squares; from it on (when
        ``robust``) each stage sets the Cauchy scale to 2.5 x the robust (MAD)
        spread of the current residuals.
      project: optional extra map applied after each clipped step (coupled bounds).
      jacobian_fn: optional ``x (P,) -> (r (M,), Jt (F, M))``, the residuals and their
        Jacobian, transposed, with respect to the ``F`` free parameters (in order), e.g. in
        closed form; default: forward mode through ``residual_fn``.
    Returns:
      The final :class:`LMState`.
    """
    idx = np.flatnonzero(np.asarray(free))
    if idx.size == 0:
        raise ValueError("lm_minimise: no free parameters")
    proj = (lambda x: x) if project is None else project

    def clip(x):
        return proj(jnp.clip(x, lower, upper))

    def forward_mode(x):
        J, r = jax.jacfwd(lambda xf: (residual_fn(x.at[idx].set(xf)),) * 2, has_aux=True)(x[idx])
        return r, J.T

    residuals_and_jacobian = forward_mode if jacobian_fn is None else jacobian_fn

    # each trial point gets its residuals and Jacobian at once, and an accepted one keeps them
    # for the next iteration: one evaluation per iteration instead of the Jacobian at the current
    # point plus the residuals at the trial one (the same iterates)
    def iteration(state: LMState, _):
        r, Jt = state.r, state.Jt
        c = state.scale
        # IRLS weights of the Cauchy loss: rho'(r)/r = 1 / (1 + r^2/c^2)
        wr = weights * jnp.where(jnp.isinf(c), 1.0, 1.0 / (1.0 + r * r / jnp.where(jnp.isinf(c), 1.0, c * c)))
        # normal equations with the points along the last axis: batched over clouds, the
        # (F, M) layout's products ran 2x faster on CPU than (M, F) (measured)
        Jw = Jt * wr[None, :]
        H = Jw @ Jt.T
        g = Jw @ r
        A = H + jnp.diag(state.lam * (jnp.diag(H) + 1e-9))
        step = -_solve_spd(A, g)
        x_new = clip(state.x.at[idx].add(step))
        r_new, Jt_new = residuals_and_jacobian(x_new)
        cost_new = _robust_cost(r_new, weights, c)
        ok = jnp.isfinite(cost_new) & (cost_new < state.cost)
        return (
            LMState(
                x=jnp.where(ok, x_new, state.x),
                cost=jnp.where(ok, cost_new, state.cost),
                lam=jnp.clip(jnp.where(ok, state.lam * 0.3, state.lam * 4.0), 1e-9, 1e9),
                scale=c,
                r=jnp.where(ok, r_new, r),
                Jt=jnp.where(ok, Jt_new, Jt),
            ),
            None,
        )

    def stage(state: LMState, k):
        mad = _weighted_median(jnp.abs(state.r), weights) * 1.4826
        c = jnp.where((k < robust_from) | (not robust), jnp.inf, jnp.maximum(2.5 * mad, 1e-6))
        state = state._replace(cost=_robust_cost(state.r, weights, c), scale=c)
        state, _ = jax.lax.scan(iteration, state, None, length=n_inner)
        return state, None

    x0 = clip(x0)
    inf = jnp.asarray(jnp.inf, x0.dtype)
    r0, Jt0 = residuals_and_jacobian(x0)
    init = tie(LMState(x0, inf, jnp.asarray(1e-3, x0.dtype), inf, r0, Jt0), x0[0])  # batched from the start (._carry)
    state, _ = jax.lax.scan(stage, init, jnp.arange(n_stages))
    return state


def _solve_spd(A: jax.Array, b: jax.Array) -> jax.Array:
    """``A^-1 b`` for a small symmetric positive definite ``A`` ``(F, F)`` (the damped normal
    equations: ``lam > 0`` keeps them definite), by Gauss-Jordan elimination without
    pivoting, unrolled: under ``vmap`` on CPU half the time of ``jnp.linalg.solve``'s LU
    (measured on blocks of 16 11 x 11 systems)."""
    n = A.shape[0]
    Ab = jnp.concatenate([A, b[:, None]], axis=1)
    for k in range(n):
        pivot_row = Ab[k] / Ab[k, k]
        Ab = (Ab - Ab[:, k:k + 1] * pivot_row[None, :]).at[k].set(pivot_row)
    return Ab[:, n]
