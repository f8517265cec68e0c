"""Category thresholds of a task function, calibrated on ToolWeb at the tool level.

The simulator's outputs are often bimodal (a blade cuts cleanly or not at all), and a GP
smooths them, so thresholds fitted on raw simulator outputs do not transfer to the GP's
predictions. Projection takes the best of a tool's candidate p-tools; the same is done
here: each ToolWeb tool's score is the largest predicted output over its p-tools, and
the thresholds maximise the agreement of the resulting categories with the tools' target
categories (``sims_mjx._calibration.fit_thresholds``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["best_outputs", "calibrate_thresholds"]


def best_outputs(tf, vectors: np.ndarray, tool_index: np.ndarray, n_tools: int) -> np.ndarray:
    """``(n_tools,)`` each tool's best predicted output of ``tf`` over its p-tools ``(K, 25)``
    (``tool_index (K,)``; clipped to ``tf.output_bounds()`` where it has them; NaN for a tool
    without p-tools): the statistic the thresholds are calibrated on."""
    from sims_mjx._calibration import best_per_tool

    raw = np.asarray(tf.predict_ptools(np.asarray(vectors, np.float64)), np.float64)
    if hasattr(tf, "output_bounds"):
        raw = np.clip(raw, *tf.output_bounds())
    return best_per_tool(raw, np.asarray(tool_index), n_tools)


def calibrate_thresholds(tf, vectors: np.ndarray, tool_index: np.ndarray, targets: np.ndarray
                         ) -> tuple[tuple[float, float, float], float, np.ndarray]:
    """Thresholds for ``tf`` from p-tools ``(K, 25)`` of tools ``tool_index (K,)`` with
    target categories ``targets (T,)`` (0 = unknown, ignored).

    Returns ``(thresholds, accuracy, best (T,))``: the three thresholds, the tool-level
    accuracy they reach, and each tool's best predicted output.
    """
    from sims_mjx._calibration import fit_thresholds

    best = best_outputs(tf, vectors, tool_index, len(targets))
    thr, acc = fit_thresholds(best, np.asarray(targets))
    return thr, acc, best
