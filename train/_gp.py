"""Exact GP regression with a squared-exponential ARD kernel (tinygp), fitted with optax.

Everything here works on *standardised* data (see :class:`Standardisation`): inputs
``(x - x_mean) / x_std`` per dimension, outputs ``(y - y_mean) / y_std``. Dimensions
that are switched off carry a ``mask`` entry 0: their inverse lengthscale is zeroed,
so one jitted likelihood serves every round of dimension elimination (no recompiles).

Log-parameters (a dict, the input of :func:`build_gp`)::

    log_ell    (d,)  log lengthscales, standardised input units
    log_amp    ()    log kernel amplitude (standardised output units)
    log_noise  ()    log observation-noise standard deviation (standardised output units)
    mean       ()    constant mean (standardised output units)

Memory: the likelihood builds the ``(m, m)`` kernel by a matmul of scaled inputs
(``|a|^2 + |b|^2 - 2 a.b``), so reverse mode keeps ``(m, d)`` and ``(m, m)`` arrays only,
never ``(m, m, d)``; hyperparameters are fitted on a random subset of at most
``FitConfig.max_subset`` points and the GP is then conditioned on all of them.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tinygp import GaussianProcess, kernels, transforms

__all__ = [
    "Params",
    "Standardisation",
    "FitConfig",
    "HyperFit",
    "init_params",
    "standardise",
    "build_gp",
    "neg_log_likelihood",
    "fit_hyperparameters",
    "condition",
    "cross_kernel",
    "predict_mean",
    "predict_variance",
]

jax.config.update("jax_enable_x64", True)

Params = dict  # {"log_ell": (d,), "log_amp": (), "log_noise": (), "mean": ()}, float64

#: Clip ranges applied inside the likelihood (keep the Cholesky well posed).
_LOG_ELL_RANGE = (-4.0, 7.0)
_LOG_AMP_RANGE = (-7.0, 4.0)
_LOG_NOISE_RANGE = (-7.0, 2.0)
_JITTER = 1e-8


class Standardisation(NamedTuple):
    """Per-dimension affine maps to the GP's standardised space.

    x_mean, x_std: ``(d,)`` raw input units; y_mean, y_std: ``()`` raw output units.
    A constant input dimension gets ``x_std = 1`` (it standardises to 0).
    """

    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: float
    y_std: float


class FitConfig(NamedTuple):
    """Hyperparameter fit settings.

    optimizer: ``"lbfgs"`` (optax L-BFGS with zoom line search) or ``"adam"``.
    steps: maximum optimiser steps. learning_rate: adam only.
    tol: stop when the per-point NLL improves by less than this over 5 steps (adam: not
      before step 50).
    max_subset: fit on at most this many points (random, seeded), then condition on all.
    """

    optimizer: str = "lbfgs"
    steps: int = 200
    learning_rate: float = 0.05
    tol: float = 1e-6
    max_subset: int = 1000


class HyperFit(NamedTuple):
    """Result of :func:`fit_hyperparameters`.

    params: the fitted log-parameter dict (float64 numpy arrays).
    nll: ``()`` final negative log marginal likelihood per point (standardised units).
    steps: optimiser steps taken. subset: ``(m,)`` int indices of the points used.
    seconds: wall time of the fit.
    """

    params: Params
    nll: float
    steps: int
    subset: np.ndarray
    seconds: float


def init_params(d: int, *, ell: float | None = None, noise: float = 0.3) -> Params:
    """Initial log-parameters for ``d`` standardised inputs (``ell`` defaults to ``sqrt(d)``)."""
    ell = float(np.sqrt(d)) if ell is None else float(ell)
    return {
        "log_ell": np.full(d, np.log(ell)),
        "log_amp": np.array(0.0),
        "log_noise": np.array(np.log(noise)),
        "mean": np.array(0.0),
    }


def standardise(X: np.ndarray, y: np.ndarray | None = None) -> Standardisation:
    """The :class:`Standardisation` of inputs ``X (n, d)`` and outputs ``y (n,)``."""
    X = np.asarray(X, np.float64)
    s = X.std(0)
    s = np.where(s > 1e-12 * np.maximum(1.0, np.abs(X.mean(0))), s, 1.0)
    if y is None:
        ym, ys = 0.0, 1.0
    else:
        y = np.asarray(y, np.float64)
        ym, ys = float(y.mean()), float(y.std())
        ys = ys if ys > 0 else 1.0
    return Standardisation(X.mean(0), s, ym, ys)


def _unpack(params: Params, mask: jax.Array | None):
    log_ell = jnp.clip(params["log_ell"], *_LOG_ELL_RANGE)
    inv_ell = jnp.exp(-log_ell)
    if mask is not None:
        inv_ell = inv_ell * mask
    amp = jnp.exp(2.0 * jnp.clip(params["log_amp"], *_LOG_AMP_RANGE))
    noise = jnp.exp(2.0 * jnp.clip(params["log_noise"], *_LOG_NOISE_RANGE))
    return inv_ell, amp, noise


def cross_kernel(A: jax.Array, B: jax.Array, amp: jax.Array) -> jax.Array:
    """``amp * exp(-0.5 |a - b|^2)`` for pre-scaled inputs ``A (n, k)``, ``B (m, k)`` -> ``(n, m)``.

    Squared distances by matmul (no ``(n, m, k)`` intermediate), clipped at 0.
    """
    sq = jnp.sum(A * A, -1)[:, None] + jnp.sum(B * B, -1)[None, :] - 2.0 * A @ B.T
    return amp * jnp.exp(-0.5 * jnp.maximum(sq, 0.0))


class _MatmulARD(kernels.Kernel):
    """``amp * ExpSquared`` on inputs pre-multiplied by ``inv_ell``; matrices by matmul.

    Same values as ``amp * transforms.Linear(inv_ell, kernels.ExpSquared())`` (tested),
    but the kernel matrix never materialises the ``(n, m, d)`` pairwise differences.
    """

    inv_ell: jax.Array
    amp: jax.Array

    def evaluate(self, X1: jax.Array, X2: jax.Array) -> jax.Array:
        r = (X1 - X2) * self.inv_ell
        return self.amp * jnp.exp(-0.5 * jnp.sum(r * r))

    def evaluate_diag(self, X: jax.Array) -> jax.Array:
        return self.amp

    def __call__(self, X1: jax.Array, X2: jax.Array | None = None) -> jax.Array:
        if X2 is None:
            return jnp.full(X1.shape[0], self.amp, X1.dtype)
        return cross_kernel(X1 * self.inv_ell, X2 * self.inv_ell, self.amp)


def build_gp(params: Params, X: jax.Array, *, mask: jax.Array | None = None, matmul: bool = True) -> GaussianProcess:
    """The exact GP on standardised inputs ``X (n, d)`` for log-parameters ``params``.

    ``mask (d,)`` (1 keep / 0 drop) switches dimensions off. ``matmul=False`` builds the
    textbook ``amp * transforms.Linear(1/ell, kernels.ExpSquared())`` (vmapped pairwise:
    ``(n, n, d)`` memory in reverse mode); the default builds the same kernel by matmul.
    """
    inv_ell, amp, noise = _unpack(params, mask)
    if matmul:
        kernel = _MatmulARD(inv_ell, amp)
    else:
        kernel = amp * transforms.Linear(inv_ell, kernels.ExpSquared())
    return GaussianProcess(kernel, X, diag=noise + _JITTER, mean=params["mean"])


def neg_log_likelihood(params: Params, X: jax.Array, y: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """Negative log marginal likelihood per point, ``()``, standardised ``X (n, d)``, ``y (n,)``."""
    return -build_gp(params, X, mask=mask).log_probability(y) / y.shape[0]


def _project(params: Params) -> Params:
    """Clip the log-parameters into their ranges (projected steps keep gradients alive)."""
    return {**params, "log_ell": jnp.clip(params["log_ell"], *_LOG_ELL_RANGE),
            "log_amp": jnp.clip(params["log_amp"], *_LOG_AMP_RANGE),
            "log_noise": jnp.clip(params["log_noise"], *_LOG_NOISE_RANGE)}


def _make_step(optimizer: str, learning_rate: float) -> tuple[optax.GradientTransformation, Callable]:
    if optimizer == "lbfgs":
        opt = optax.lbfgs()

        def step(params, state, X, y, mask):
            def f(p):
                return neg_log_likelihood(p, X, y, mask)

            value, grad = optax.value_and_grad_from_state(f)(params, state=state)
            updates, state = opt.update(grad, state, params, value=value, grad=grad, value_fn=f)
            return _project(optax.apply_updates(params, updates)), state, value

    elif optimizer == "adam":
        opt = optax.adam(learning_rate)

        def step(params, state, X, y, mask):
            value, grad = jax.value_and_grad(neg_log_likelihood)(params, X, y, mask)
            updates, state = opt.update(grad, state, params)
            return _project(optax.apply_updates(params, updates)), state, value

    else:
        raise ValueError(f"optimizer must be 'lbfgs' or 'adam', got {optimizer!r}")
    return opt, step


_STEPS: dict[tuple[str, float], tuple] = {}


def _jitted_step(optimizer: str, learning_rate: float):
    """One jitted optimiser step per (optimizer, learning rate): reused across fits of equal shape."""
    key = (optimizer, float(learning_rate) if optimizer == "adam" else 0.0)
    if key not in _STEPS:
        opt, step = _make_step(optimizer, learning_rate)
        _STEPS[key] = (opt, jax.jit(step))
    return _STEPS[key]


def fit_hyperparameters(
    key: jax.Array,
    X: np.ndarray,
    y: np.ndarray,
    *,
    mask: np.ndarray | None = None,
    init: Params | None = None,
    config: FitConfig | None = None,
    callback: Callable[[int, float], None] | None = None,
) -> HyperFit:
    """Maximise the marginal likelihood over the log-parameters.

    Args:
      key: PRNG key (chooses the subset when ``n > config.max_subset``).
      X: ``(n, d)`` standardised inputs. y: ``(n,)`` standardised outputs.
      mask: ``(d,)`` 1 keep / 0 dropped dimension (default all kept).
      init: starting log-parameters (default :func:`init_params`).
      callback: called as ``callback(step, nll)`` every 10 steps (progress).
    Returns:
      :class:`HyperFit`. Falls back to adam if L-BFGS produces a non-finite value.
    """
    config = FitConfig() if config is None else config
    X = np.asarray(X, np.float64)
    y = np.asarray(y, np.float64)
    n, d = X.shape
    if y.shape != (n,):
        raise ValueError(f"y must have shape ({n},) to match X {X.shape}, got {y.shape}")
    mask = np.ones(d) if mask is None else np.asarray(mask, np.float64)
    if mask.shape != (d,):
        raise ValueError(f"mask must have shape ({d},), got {mask.shape}")
    m = min(n, int(config.max_subset))
    subset = np.sort(np.asarray(jax.random.choice(key, n, (m,), replace=False))) if m < n else np.arange(n)
    Xs, ys, mk = jnp.asarray(X[subset]), jnp.asarray(y[subset]), jnp.asarray(mask)
    params0 = init_params(d) if init is None else init
    params0 = _project(jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), params0))
    t0 = time.perf_counter()

    def run(optimizer: str) -> tuple[Params, float, int]:
        opt, step = _jitted_step(optimizer, config.learning_rate)
        params, state = params0, opt.init(params0)
        hist: list[float] = []
        best = (params0, np.inf)
        for i in range(int(config.steps)):
            new, state, value = step(params, state, Xs, ys, mk)
            v = float(value)  # the NLL at ``params`` (before this step)
            if not np.isfinite(v):
                return best[0], best[1], i
            if v < best[1]:
                best = (params, v)
            hist.append(v)
            params = new
            if callback is not None and i % 10 == 0:
                callback(i, v)
            if len(hist) > (5 if optimizer == "lbfgs" else 50) and hist[-6] - hist[-1] < config.tol:
                break
        v = float(neg_log_likelihood(params, Xs, ys, mk))
        if np.isfinite(v) and v < best[1]:
            best = (params, v)
        return best[0], best[1], len(hist)

    params, nll, steps = run(config.optimizer)
    if not np.isfinite(nll) and config.optimizer != "adam":
        params, nll, steps = run("adam")
    params = {k: np.asarray(v, np.float64) for k, v in params.items()}
    return HyperFit(params, float(nll), int(steps), subset, time.perf_counter() - t0)


@jax.jit
def _alpha(params: Params, X: jax.Array, y: jax.Array, mask: jax.Array) -> jax.Array:
    gp = build_gp(params, X, mask=mask)
    return gp.solver.solve_triangular(gp.solver.solve_triangular(y - params["mean"]), transpose=True)


def condition(params: Params, X: np.ndarray, y: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """``alpha = (K + noise I)^-1 (y - mean)``, ``(n,)``, on all standardised ``X (n, d)``, ``y (n,)``."""
    X = jnp.asarray(X, jnp.float64)
    mask = jnp.ones(X.shape[1]) if mask is None else jnp.asarray(mask, jnp.float64)
    return np.asarray(_alpha(params, X, jnp.asarray(y, jnp.float64), mask))


def predict_mean(
    params: Params, X: np.ndarray, alpha: np.ndarray, Xnew: np.ndarray, mask: np.ndarray | None = None,
    chunk: int = 8192,
) -> np.ndarray:
    """Posterior mean ``(b,)`` (standardised units) at standardised ``Xnew (b, d)``, in chunks."""
    inv_ell, amp, _ = _unpack(params, None if mask is None else jnp.asarray(mask, jnp.float64))
    A = jnp.asarray(X) * inv_ell
    out = []
    for s in range(0, Xnew.shape[0], chunk):
        B = jnp.asarray(Xnew[s:s + chunk]) * inv_ell
        out.append(np.asarray(cross_kernel(B, A, amp) @ alpha + params["mean"]))
    return np.concatenate(out) if out else np.zeros(0)


def predict_variance(
    params: Params, X: np.ndarray, Xnew: np.ndarray, mask: np.ndarray | None = None, chunk: int = 4096,
) -> np.ndarray:
    """Posterior variance of the latent function ``(b,)`` (standardised units), in chunks."""
    mk = jnp.ones(X.shape[1]) if mask is None else jnp.asarray(mask, jnp.float64)
    gp = build_gp(params, jnp.asarray(X), mask=mk)
    inv_ell, amp, _ = _unpack(params, mk)
    A = jnp.asarray(X) * inv_ell
    out = []
    for s in range(0, Xnew.shape[0], chunk):
        Ks = cross_kernel(jnp.asarray(Xnew[s:s + chunk]) * inv_ell, A, amp)
        v = gp.solver.solve_triangular(Ks.T)
        out.append(np.asarray(jnp.maximum(amp - jnp.sum(v * v, 0), 0.0)))
    return np.concatenate(out) if out else np.zeros(0)
