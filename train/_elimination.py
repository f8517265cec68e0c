"""ARD dimension elimination (METHOD.md 7): drop inputs whose lengthscale exceeds their range.

Importance of dimension ``i`` = ``range_i / ell_i``. Both are taken in the GP's
*standardised* input units; the ratio is the same in raw units (standardising divides
both by ``x_std``), so the number means "how many lengthscales the data spans along
this input". Dimensions with importance below ``threshold`` (1) are dropped, the GP is
refitted (warm-started) on the rest, and this repeats until every remaining dimension
has importance >= 1. At least one dimension (the most important) always survives.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import numpy as np

from ._gp import _LOG_ELL_RANGE, FitConfig, HyperFit, Params, fit_hyperparameters

__all__ = ["EliminationRound", "EliminationResult", "importances", "eliminate_dimensions"]


class EliminationRound(NamedTuple):
    """One refit: ``kept`` ``(k,)`` int dims fitted this round, their ``importance`` ``(k,)``,
    the per-point ``nll``, and the dims ``dropped`` ``(j,)`` after it."""

    kept: np.ndarray
    importance: np.ndarray
    nll: float
    dropped: np.ndarray


class EliminationResult(NamedTuple):
    """Outcome of :func:`eliminate_dimensions`.

    kept: ``(k,)`` int, the surviving input dimensions (indices into the inputs).
    importance: ``(k,)`` their importances in the final fit (all >= threshold, unless
      only the single most important dimension was kept by force).
    fit: the final :class:`~train._gp.HyperFit` (its ``log_ell`` is ``(d,)``; only ``kept`` matter).
    history: tuple of :class:`EliminationRound`, first fit first.
    """

    kept: np.ndarray
    importance: np.ndarray
    fit: HyperFit
    history: tuple


def importances(params: Params, X: np.ndarray) -> np.ndarray:
    """``(d,)`` range / lengthscale per dimension (standardised ``X (n, d)``; clipped ``ell``)."""
    X = np.asarray(X)
    rng = X.max(0) - X.min(0)
    ell = np.exp(np.clip(np.asarray(params["log_ell"]), *_LOG_ELL_RANGE))
    return rng / ell


def eliminate_dimensions(
    key: jax.Array,
    X: np.ndarray,
    y: np.ndarray,
    *,
    threshold: float = 1.0,
    max_rounds: int = 10,
    init: Params | None = None,
    config: FitConfig | None = None,
    first: HyperFit | None = None,
    on_round: Callable[[EliminationRound, HyperFit], None] | None = None,
    guard: float | None = None,
) -> EliminationResult:
    """Fit, drop dimensions with importance < ``threshold``, refit; repeat until none drop.

    Args:
      key: PRNG key (the fitting subset; the same subset every round).
      X: ``(n, d)`` standardised inputs; y: ``(n,)`` standardised outputs.
      first: an already fitted all-dimension :class:`HyperFit` to start from (resume).
      on_round: called after each round (checkpointing, progress).
      guard: None (the paper's rule, default) or a per-point NLL increase: if a refit
        after dropping is worse than the fit before it by more than ``guard``, the
        dropped dims are restored and elimination stops (recorded in the history as a
        round with nothing dropped). The range / lengthscale rule drops inputs with
        near-linear effects (long lengthscales), which can ruin a model.
    """
    X = np.asarray(X, np.float64)
    d = X.shape[1]
    mask = np.ones(d)
    fit = first if first is not None else fit_hyperparameters(key, X, y, mask=mask, init=init, config=config)
    history = []
    for _ in range(max_rounds):
        kept = np.flatnonzero(mask)
        imp = importances(fit.params, X)[kept]
        drop = kept[imp < threshold]
        if drop.size == kept.size:  # keep the most important one
            drop = np.delete(kept, np.argmax(imp))
        rnd = EliminationRound(kept, imp, fit.nll, drop)
        history.append(rnd)
        if on_round is not None:
            on_round(rnd, fit)
        if drop.size == 0:
            break
        mask[drop] = 0.0
        new = fit_hyperparameters(key, X, y, mask=mask, init=fit.params, config=config)
        if guard is not None and new.nll > fit.nll + guard:
            mask[drop] = 1.0
            history.append(EliminationRound(kept, imp, new.nll, np.zeros(0, int)))
            break
        fit = new
    else:  # max_rounds reached while still dropping: record the state after the last refit
        kept = np.flatnonzero(mask)
        history.append(EliminationRound(kept, importances(fit.params, X)[kept], fit.nll, np.zeros(0, int)))
    kept = np.flatnonzero(mask)
    return EliminationResult(kept, importances(fit.params, X)[kept], fit, tuple(history))
