"""Gradient-guided ("Lamarckian") projection (METHOD.md 9).

From the best random candidates, take optax Adam steps on
``w_task * task_n(p) - w_fit * fit_n(S_g, S_a; cloud)`` with respect to both SQs'
continuous parameters (scale, shape exponents, ZYZ angles, centre, tapering), where
``task_n`` and ``fit_n`` are the task output and the union fit score normalised by the
random candidates' ranges (the same normalisation as the vote), ``task_n`` capped at
``1 + headroom``. The cap (default: at the best random candidate's output) is there because
the task range of a poor tool's candidates is narrow: uncapped, a small rise in the GP mean
outweighs a large loss of fit, and on ToolWeb the refinement then inflated the winners'
categories (lifting accuracy 0.61 -> 0.26 against random seeding; capped, 0.33: the rest is
the shipped thresholds, fitted to another statistic, docs/RESULTS.md). Everything on the path
(SQ sampling, p-tool frame, mass properties, the GP mean) is JAX, so ``jax.grad`` runs
end to end. The kind (ellipsoid / paraboloid) and the bending radius stay fixed: a
radius of 0 means "not bent", a discrete choice gradients cannot make.
"""

from __future__ import annotations

from functools import partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

import ptool_jax as pt
from ptool_jax._aot import exported
from ptool_jax._carry import tie
from ptool_jax._nearest import pairwise_sq as _pairwise_sq
from ptool_jax._sampling import _sample_points

from ._candidates import SCORE_GRID
from ._defaults import GRADIENT_STEPS

__all__ = ["GradientConfig", "RefinedCandidates", "union_fit", "refine"]


class GradientConfig(NamedTuple):
    """Settings of the gradient-guided refinement."""

    top_k: int = 8  # random candidates refined
    steps: int = GRADIENT_STEPS  # Adam steps
    learning_rate: float = 0.02  # in the normalised parameter units below
    n_samples: int = 256  # surface samples per SQ for the fit term
    # the normalised task term is capped at 1 + headroom (1 = the best random candidate's output)
    headroom: float = 0.0


class RefinedCandidates(NamedTuple):
    """Refined p-tools (``k`` of them), cloud frame."""

    grasp: pt.Superquadric  # (k,)
    action: pt.Superquadric  # (k,)
    raw: np.ndarray  # (k,) task output
    fit: np.ndarray  # (k,) m, union fit score
    vote: np.ndarray  # (k,) normalised weighted vote, task term capped (same scale as the random candidates')


_SCALE_MIN, _SCALE_MAX = 1e-3, 1.0  # m
_SHAPE_MIN, _SHAPE_MAX = 0.1, 2.0
_TAPER_MAX = 1.0


def union_fit(grasp: pt.Superquadric, action: pt.Superquadric, points: jax.Array, mask: jax.Array,
              key: jax.Array, n_samples: int = 256) -> jax.Array:
    """``D(P, S_g u S_a) + D(S_g u S_a, P)`` in m, differentiable in both SQs' parameters.

    The same score as :func:`project._candidates.pair_fit_scores` (equal samples per part,
    the same resampling grid). The nearest neighbours are found without gradients (one
    matrix product, float32, on coordinates centred on the cloud) and only the matched
    pairs' distances are differentiated: the gradient of a minimum is the gradient at
    its argmin, so values and gradients are those of the full distance matrix (up to
    float32 ties). Measured on 2 cores (1000 points, 512 samples, 8 candidates): value and
    gradient 4.6x faster than autodiff through the full matrix with the default sampling
    grid; one refinement (40 steps) 4.9x faster.
    """
    kg, ka = jax.random.split(key)
    S = jnp.concatenate([_sample_points(grasp, kg, n_samples, SCORE_GRID, None),
                         _sample_points(action, ka, n_samples, SCORE_GRID, None)])
    centre = jnp.sum(points * mask[:, None], 0) / jnp.sum(mask)
    d2 = _pairwise_sq(jax.lax.stop_gradient(points - centre).astype(jnp.float32),
                      jax.lax.stop_gradient(S - centre).astype(jnp.float32))
    j = jnp.argmin(d2, axis=1)  # each point's nearest sample
    i = jnp.argmin(jnp.where(mask[:, None] > 0, d2, jnp.inf), axis=0)  # each sample's nearest real point
    w = mask / jnp.sum(mask)
    d_p = jnp.sqrt(jnp.sum((points - S[j]) ** 2, axis=1) + 1e-12)
    d_s = jnp.sqrt(jnp.sum((S - points[i]) ** 2, axis=1) + 1e-12)
    return jnp.sum(w * d_p) + jnp.mean(d_s)


def _to_params(sq: pt.Superquadric, length: jax.Array) -> dict:
    return dict(log_scale=jnp.log(sq.scale), shape=sq.shape, euler=sq.euler_zyz, centre=sq.centre / length,
                taper=sq.taper)


def _from_params(p: dict, like: pt.Superquadric, length: jax.Array) -> pt.Superquadric:
    return like.replace(scale=jnp.clip(jnp.exp(p["log_scale"]), _SCALE_MIN, _SCALE_MAX),
                        shape=jnp.clip(p["shape"], _SHAPE_MIN, _SHAPE_MAX), euler_zyz=p["euler"],
                        centre=p["centre"] * length, taper=jnp.clip(p["taper"], -_TAPER_MAX, _TAPER_MAX))


def _project_params(p: dict) -> dict:
    """Keep parameters inside their bounds after a step (projected gradient)."""
    return dict(p, log_scale=jnp.clip(p["log_scale"], np.log(_SCALE_MIN), np.log(_SCALE_MAX)),
                shape=jnp.clip(p["shape"], _SHAPE_MIN, _SHAPE_MAX),
                taper=jnp.clip(p["taper"], -_TAPER_MAX, _TAPER_MAX))


class _Static:
    """Identity-hashed wrapper so a task function's ``predict`` can be a static jit argument."""

    def __init__(self, fn: Callable):
        self.fn = fn

    def __call__(self, x):
        return self.fn(x)


_WRAPPED: dict[tuple[int, str], _Static] = {}


def _static(fn: Callable) -> _Static:
    """One wrapper per task-function object (bound methods are new objects on every access)."""
    owner = getattr(fn, "__self__", None)
    key = (id(owner), fn.__name__) if owner is not None else (id(fn), "")
    if key not in _WRAPPED:
        _WRAPPED[key] = _Static(fn)
    return _WRAPPED[key]


def _path(g0, a0, key, P, Msk, length, mass, norm, predict, w_fit, w_task, config):
    t_lo, t_span, f_lo, f_span = norm[0], norm[1], norm[2], norm[3]

    def evaluate(params):
        g, a = _from_params(params[0], g0, length), _from_params(params[1], a0, length)
        feat = pt.PTool.from_superquadrics(g, a, mass).features()
        raw = jnp.clip(predict(feat[None])[0], norm[4], norm[5])  # within the task function's evidence
        fit = union_fit(g, a, P, Msk, key, config.n_samples)
        task_n = jnp.minimum((raw - t_lo) / t_span, 1.0 + config.headroom)
        vote = w_fit * (1.0 - (fit - f_lo) / f_span) + w_task * task_n
        return vote, (raw, fit)

    opt = optax.adam(config.learning_rate)
    vg = jax.value_and_grad(evaluate, has_aux=True)
    params = (_to_params(g0, length), _to_params(a0, length))

    def keep_best(best, cand):
        better = cand[0] > best[0]
        return jax.tree.map(lambda new, old: jnp.where(better, new, old), cand, best)

    def step(carry, _):
        params, state, best = carry
        (vote, (raw, fit)), grad = vg(params)
        best = keep_best(best, (vote, raw, fit, params))
        upd, state = opt.update(jax.tree.map(lambda x: -x, grad), state, params)
        params = tuple(_project_params(p) for p in optax.apply_updates(params, upd))
        return (params, state, best), None

    v0, (r0, f0) = evaluate(params)
    # tied to the start, so the carry is batched from vmap's first pass (ptool_jax._carry)
    carry = tie((params, opt.init(params), (v0, r0, f0, params)), v0)
    (params, _, best), _ = jax.lax.scan(step, carry, None, length=config.steps)
    vl, (rl, fl) = evaluate(params)
    vote, raw, fit, bp = keep_best(best, (vl, rl, fl, params))
    return _from_params(bp[0], g0, length), _from_params(bp[1], a0, length), raw, fit, vote


def _refine_vmapped(grasp, action, keys, P, Msk, length, mass, norm, predict, w_fit, w_task, config):
    one = lambda g, a, k: _path(g, a, k, P, Msk, length, mass, norm, predict, w_fit, w_task, config)  # noqa: E731
    return jax.vmap(one)(grasp, action, keys)


_refine_batch = jax.jit(_refine_vmapped, static_argnames=("predict", "w_fit", "w_task", "config"))


@partial(jax.jit, static_argnames=("chunk", "w_fit", "w_task", "config"))
def _refine_model_program(grasp, action, keys, P, Msk, length, mass, norm, model, chunk, w_fit, w_task, config):
    """:func:`_refine_batch` for a ``train.TaskFunction``, its GP an argument (``model``: the
    :class:`train.TaskFunctionArrays` as a plain tuple) instead of a static function, so the
    program's key is stable across processes and it can be stored (``ptool_jax._aot``)."""
    from train._task_function import TaskFunctionArrays, predict_features

    arr = TaskFunctionArrays(*model)
    return _refine_vmapped(grasp, action, keys, P, Msk, length, mass, norm,
                           lambda F: predict_features(arr, F, chunk=chunk), w_fit, w_task, config)


#: loaded from disk in a fresh process while the compile cache is on (tracing the
#: refinement took about 7 s per task in every process: ``ptool demo --mode gradient
#: --steps 5`` 51 s warm against 14 s in random mode, measured 2026-12-22)
_refine_model = exported(_refine_model_program, static_argnames=("chunk", "w_fit", "w_task", "config"))


def _shipped_model(predict: Callable):
    """``(arrays, chunk)`` when ``predict`` is a ``train.TaskFunction``'s own ``predict``
    (float64, default chunk), else None (any other differentiable function)."""
    from train import TaskFunction
    from train._task_function import auto_chunk

    owner = getattr(predict, "__self__", None)
    if isinstance(owner, TaskFunction) and getattr(predict, "__func__", None) is TaskFunction.predict:
        return tuple(owner.arrays(jnp.float64)), auto_chunk(len(owner.x_train))
    return None


def refine(grasp: pt.Superquadric, action: pt.Superquadric, mass: float, predict: Callable[[jax.Array], jax.Array],
           points: np.ndarray, mask: np.ndarray, key: jax.Array, *, weights: tuple[float, float],
           task_range: tuple[float, float], fit_range: tuple[float, float],
           output_bounds: tuple[float, float] | None = None,
           config: GradientConfig = GradientConfig()) -> RefinedCandidates:
    """Refine ``k`` candidate pairs (batched SQs ``(k,)``, cloud frame) by gradient ascent on the vote.

    Args:
      predict: the task function's ``features (..., 31) -> raw (...)`` (JAX, differentiable).
        A ``train.TaskFunction``'s own ``predict`` runs a program that takes the GP as an
        argument (stored on disk with the compile cache); any other function is a static
        argument of one compiled program: pass the same object every call.
      points, mask: ``(n, 3)`` m / ``(n,)`` the cloud used for the fit term.
      weights: ``(w_fit, w_task)``; task_range / fit_range: ``(min, max)`` of the random
        candidates' task outputs / fit scores, the vote's normalisation.
      output_bounds: the task function's output range; the objective clips to it.
    Returns:
      The refined pairs, each the best iterate (by vote) along its own path, never worse
      than its start.
    """
    w_fit, w_task = (float(w) for w in weights)
    pts = np.asarray(points, np.float64)
    msk = np.asarray(mask, np.float64)
    length = float(np.ptp(pts[msk > 0], axis=0).max() * 0.1 + 1e-6)
    t_lo, t_hi = (float(v) for v in task_range)
    f_lo, f_hi = (float(v) for v in fit_range)
    o_lo, o_hi = output_bounds if output_bounds is not None else (-np.inf, np.inf)
    norm = jnp.asarray([t_lo, max(t_hi - t_lo, 1e-12), f_lo, max(f_hi - f_lo, 1e-12), o_lo, o_hi])
    keys = jax.random.split(key, grasp.scale.shape[0])
    args = (grasp, action, keys, jnp.asarray(pts), jnp.asarray(msk), jnp.asarray(length),
            jnp.asarray(mass, jnp.float64), norm)
    model = _shipped_model(predict)
    if model is not None:
        g, a, raw, fit, vote = _refine_model(*args, model[0], chunk=model[1], w_fit=w_fit, w_task=w_task,
                                             config=config)
    else:
        g, a, raw, fit, vote = _refine_batch(*args, _static(predict), w_fit, w_task, config)
    return RefinedCandidates(g, a, np.asarray(raw), np.asarray(fit), np.asarray(vote))
