"""Evaluation metrics (METHOD.md 10) and the baselines they must be read against.

Categories are integers 1..4. Metric 1 = mean over tools of ``1 - (s - g)^2 / (c - 1)^2``.
On the shipped label sets a constant guess of 2 already scores Metric 1 ~0.86, so exact,
balanced accuracy, rank correlation and tool selection are reported beside it.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = [
    "N_CATEGORIES", "metric1", "accuracy", "per_category_accuracy", "balanced_accuracy", "confusion_matrix",
    "spearman", "selection_hit", "random_baseline", "constant_baselines", "task_metrics",
]

N_CATEGORIES = 4


def _cats(x) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"expected a non-empty 1-D array of categories, got shape {a.shape}")
    if np.any((a < 1) | (a > N_CATEGORIES)) or np.any(a != np.round(a)):
        raise ValueError(f"categories must be integers 1..{N_CATEGORIES}, got {np.unique(a)}")
    return a.astype(int)


def metric1(pred, true) -> float:
    """The paper's Metric 1 in [0, 1] (1 = every tool right)."""
    p, t = _cats(pred), _cats(true)
    return float(np.mean(1.0 - (p - t) ** 2 / (N_CATEGORIES - 1) ** 2))


def accuracy(pred, true) -> float:
    """Fraction of tools whose category is exactly right."""
    return float(np.mean(_cats(pred) == _cats(true)))


def per_category_accuracy(pred, true) -> dict[int, float | None]:
    """Accuracy among the tools of each true category (None where a category has no tool)."""
    p, t = _cats(pred), _cats(true)
    return {c: (float(np.mean(p[t == c] == c)) if np.any(t == c) else None) for c in range(1, N_CATEGORIES + 1)}


def balanced_accuracy(pred, true) -> float:
    """Mean of the per-category accuracies over the categories present (constant guess: 1/#present)."""
    vals = [v for v in per_category_accuracy(pred, true).values() if v is not None]
    return float(np.mean(vals))


def confusion_matrix(pred, true) -> np.ndarray:
    """``(4, 4)`` counts, rows = true category 1..4, columns = predicted."""
    p, t = _cats(pred), _cats(true)
    m = np.zeros((N_CATEGORIES, N_CATEGORIES), int)
    np.add.at(m, (t - 1, p - 1), 1)
    return m


def spearman(raw, true) -> float | None:
    """Spearman rank correlation of the predicted raw outputs with the true categories
    (None when either is constant)."""
    from scipy.stats import spearmanr

    r = np.asarray(raw, float)
    t = np.asarray(true, float)
    if len(r) < 3 or np.ptp(r) == 0 or np.ptp(t) == 0:
        return None
    return float(spearmanr(r, t).statistic)


def selection_hit(raw, true) -> bool:
    """Is the tool with the highest predicted output one of the best-labelled tools?"""
    r, t = np.asarray(raw, float), _cats(true)
    return bool(t[int(np.argmax(r))] == t.max())


def random_baseline(true, draws: int = 100_000, seed: int = 0) -> dict[str, float]:
    """Metric 1 of uniformly random ratings: mean, sd and the value a random rating
    exceeds with probability 0.05 (above it a system is better than chance, p < 0.05)."""
    t = _cats(true)
    rng = np.random.default_rng(seed)
    scores = np.empty(draws)
    for s in range(0, draws, 10_000):
        n = min(10_000, draws - s)
        r = rng.integers(1, N_CATEGORIES + 1, size=(n, len(t)))
        scores[s:s + n] = np.mean(1.0 - (r - t) ** 2 / (N_CATEGORIES - 1) ** 2, axis=1)
    return {"mean": float(scores.mean()), "sd": float(scores.std()), "p05": float(np.quantile(scores, 0.95))}


def constant_baselines(true) -> dict[int, dict[str, float]]:
    """Metric 1, accuracy and balanced accuracy of predicting the same category for every tool."""
    t = _cats(true)
    out = {}
    for c in range(1, N_CATEGORIES + 1):
        p = np.full_like(t, c)
        out[c] = {"metric1": metric1(p, t), "accuracy": accuracy(p, t), "balanced_accuracy": balanced_accuracy(p, t)}
    return out


def task_metrics(pred: Sequence[int], true: Sequence[int], raw: Sequence[float]) -> dict:
    """Every metric of one task (or of all tasks pooled) as a JSON-able dict."""
    return {
        "n": len(true),
        "metric1": metric1(pred, true),
        "accuracy": accuracy(pred, true),
        "balanced_accuracy": balanced_accuracy(pred, true),
        "per_category_accuracy": {str(k): v for k, v in per_category_accuracy(pred, true).items()},
        "confusion": confusion_matrix(pred, true).tolist(),
        "spearman": spearman(raw, true),
        "selection_hit": selection_hit(raw, true),
    }
