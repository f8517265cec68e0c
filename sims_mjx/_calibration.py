"""Category thresholds: fitted on ToolWeb (TASKS.md, Calibration), saved with the code, versioned.

A tool's category is that of its best p-tool (the max output over its p-tools); the
three thresholds of a task are chosen to maximise the fraction of ToolWeb tools whose
category matches the target (human labels for hammering, lifting and scooping; for
rolling and cutting the categories the authors' Gazebo outputs imply with the original
thresholds). ``calibration.json`` next to this module holds the result; a task without
an entry falls back to its module's provisional ``THRESHOLDS``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["CALIBRATION_FILE", "OBJECTIVES", "thresholds", "fit_thresholds", "best_per_tool"]

CALIBRATION_FILE = Path(__file__).with_name("calibration.json")


def thresholds(task: str) -> tuple[float, float, float]:
    """The calibrated thresholds of ``task`` (or the task module's provisional ones)."""
    if CALIBRATION_FILE.is_file():
        entry = json.loads(CALIBRATION_FILE.read_text()).get("tasks", {}).get(task)
        if entry is not None:
            return tuple(float(x) for x in entry["thresholds"])  # type: ignore[return-value]
    from .tasks import get_task

    return tuple(get_task(task).THRESHOLDS)  # type: ignore[return-value]


def best_per_tool(outputs: np.ndarray, tool_index: np.ndarray, n_tools: int) -> np.ndarray:
    """``(n_tools,)`` max output over each tool's p-tools (NaN = failed runs ignored; NaN if all failed)."""
    best = np.full(n_tools, -np.inf)
    o = np.where(np.isfinite(outputs), outputs, -np.inf)
    np.maximum.at(best, tool_index, o)
    return np.where(np.isfinite(best), best, np.nan)


#: What :func:`fit_thresholds` can maximise.
OBJECTIVES = ("accuracy", "balanced", "metric1")


def fit_thresholds(best: np.ndarray, target: np.ndarray, grid: int = 48, objective: str = "accuracy"
                   ) -> tuple[tuple[float, float, float], float]:
    """Thresholds ``t1 < t2 < t3`` maximising the agreement of ``categorize(best)`` with ``target``.

    ``objective``: ``"accuracy"`` (fraction of tools in their target category),
    ``"balanced"`` (the mean over the target categories present of their accuracy, so a
    rare category counts as much as a common one) or ``"metric1"`` (the paper's Metric 1,
    the mean of ``1 - (category - target)^2 / 9``: a near miss costs little, a 1-for-4 swap
    everything). Candidates are midpoints between the
    sorted distinct outputs (thinned to ``grid`` quantiles, plus both ends); ties go to
    the widest margins (the median candidate among the best). Tools with a NaN output or
    no target (0) are ignored. Returns ``(thresholds, objective value)``.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(map(repr, OBJECTIVES))}, got {objective!r}")
    b = np.asarray(best, float)
    t = np.asarray(target, int)
    ok = np.isfinite(b) & (t >= 1)
    b, t = b[ok], t[ok]
    if len(b) == 0:
        raise ValueError("no tool has both an output and a target category")
    u = np.unique(b)
    mids = (u[1:] + u[:-1]) / 2 if len(u) > 1 else u
    cand = np.unique(np.concatenate([[u[0] - 1e-9, u[-1] + 1e-9],
                                     np.quantile(mids, np.linspace(0, 1, min(grid, len(mids))))]))
    K = len(cand)
    if K < 3:
        raise ValueError("need at least two distinct outputs to place three thresholds")
    # per-tool weight (the objective is the weighted sum of hits, or of Metric 1's per-tool
    # terms, over ``norm``): 1 each over n (accuracy, metric1), or 1/n_c each over the number
    # of categories (balanced)
    cats, counts = np.unique(t, return_counts=True)
    if objective != "balanced":
        w, norm = np.ones(len(t)), float(len(t))
    else:
        w, norm = 1.0 / counts[np.searchsorted(cats, t)], float(len(cats))
    above = (b[None, :] >= cand[:, None])  # above[k, i]: tool i reaches candidate k
    best_val, best_sets = -1.0, []
    for i in range(K):
        for j in range(i + 1, K - 1):
            c12 = 1 + above[i].astype(int) + above[j]
            c = c12[None, :] + above[j + 1:]  # every k > j at once
            vals = (1.0 - (c - t[None, :]) ** 2 / 9.0 if objective == "metric1" else c == t[None, :]) @ w
            m = float(vals.max())
            hits = [(i, j, j + 1 + int(k)) for k in np.flatnonzero(np.abs(vals - m) <= 1e-12)]
            if m > best_val + 1e-12:
                best_val, best_sets = m, hits
            elif abs(m - best_val) <= 1e-12:
                best_sets += hits
    i, j, k = best_sets[len(best_sets) // 2]
    return (float(cand[i]), float(cand[j]), float(cand[k])), best_val / norm
