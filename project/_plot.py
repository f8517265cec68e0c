"""Pictures of an assessment: the cloud with its grasp (red) and action (green) regions and the
fitted SQs (like the paper's Fig. 1), and the tool posed for the task."""

from __future__ import annotations

import os

import numpy as np

import ptool_jax as pt

__all__ = ["plot_assessment"]

_GRASP, _ACTION, _OTHER = "#d62728", "#2ca02c", "#b0b0b0"
_MAX_DRAWN = 4000


def _grid(sq) -> np.ndarray:
    """``(nu + 1, nv + 1, 3)`` closed surface grid of one SQ (m), as ``ptool fit --png`` draws it."""
    from ptool_jax._plot import _surface_grid

    return _surface_grid(sq)


def _equal_axes(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(0), pts.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05 + 1e-9
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))


def _draw_sq(ax, grid: np.ndarray, colour: str) -> None:
    step = max(1, grid.shape[0] // 12)
    ax.plot_wireframe(grid[..., 0], grid[..., 1], grid[..., 2], rstride=step, cstride=max(1, grid.shape[1] // 16),
                      color=colour, linewidth=0.5, alpha=0.7)


def plot_assessment(points: np.ndarray, result, path: str | os.PathLike, title: str | None = None) -> None:
    """Write a PNG: left, the cloud (grasp points red, action green) with both fitted SQs;
    right, the tool in the task frame (``result.pose``), the task's action direction drawn.

    Args:
      points: ``(N, 3)`` m, the cloud that was assessed; result: a ``ProjectionResult``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = np.asarray(points, float)
    rng = np.random.default_rng(0)
    show = rng.permutation(len(points))[:_MAX_DRAWN]
    colour = np.full(len(points), _OTHER, dtype=object)
    colour[result.action_indices] = _ACTION
    colour[result.grasp_indices] = _GRASP if not result.single_part else _ACTION
    g_grid, a_grid = _grid(result.grasp_sq), _grid(result.action_sq)

    fig = plt.figure(figsize=(10, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    p = points[show]
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=list(colour[show]), s=1.5, depthshade=False)
    _draw_sq(ax, g_grid, _GRASP)
    if not result.single_part:
        _draw_sq(ax, a_grid, _ACTION)
    _equal_axes(ax, p)
    ax.set_title("cloud: grasp (red), action (green)", fontsize=9)

    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    T = np.asarray(result.pose)

    def tf(x):
        return x @ T[:3, :3].T + T[:3, 3]

    q = tf(p)
    ax2.scatter(q[:, 0], q[:, 1], q[:, 2], c=list(colour[show]), s=1.5, depthshade=False)
    _draw_sq(ax2, tf(g_grid.reshape(-1, 3)).reshape(g_grid.shape), _GRASP)
    if not result.single_part:
        _draw_sq(ax2, tf(a_grid.reshape(-1, 3)).reshape(a_grid.shape), _ACTION)
    try:
        from sims_mjx._geometry import TASK_DIRECTIONS

        a_vec, _ = (np.asarray(v, float) for v in TASK_DIRECTIONS[result.task])
        c = tf(np.asarray(result.action_sq.centre)[None])[0]
        L = 0.5 * np.ptp(q, axis=0).max()
        ax2.quiver(*c, *(a_vec * L), color="k", linewidth=1.5)
    except (ImportError, KeyError):
        pass
    _equal_axes(ax2, q)
    ax2.set_xlabel("x")
    ax2.set_ylabel("y")
    ax2.set_zlabel("z")
    ax2.set_title("posed for the task (grasp centre at origin; arrow: action direction)", fontsize=9)
    fig.suptitle(title or f"{result.task}: category {result.category} (score {result.score:.3g})", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
