"""Pieces every task scene shares: input checks, a fresh spec with the task's physics, pose offsets."""

from __future__ import annotations

import mujoco
import numpy as np

from .._types import ToolGeometry

__all__ = ["checked_perturbation", "new_spec", "rotvec_quat"]


def checked_perturbation(name: str, n_geoms: int, tool: ToolGeometry, perturbation) -> np.ndarray:
    """The ``(6,)`` perturbation as floats (``None`` = zeros), after checking that ``tool``
    has the task's ``n_geoms`` primitives; ``ValueError`` otherwise."""
    if len(tool.geom_type) != n_geoms:
        raise ValueError(f"{name} needs a ToolGeometry with {n_geoms} geoms, got {len(tool.geom_type)}")
    p = np.zeros(6) if perturbation is None else np.asarray(perturbation, float)
    if p.shape != (6,):
        raise ValueError(f"perturbation must have shape (6,), got {p.shape}")
    return p


def new_spec(name: str, timestep: float, gravity: float) -> mujoco.MjSpec:
    """An empty ``MjSpec`` named ``name`` with timestep (s) and vertical gravity (m/s^2) set."""
    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.option.timestep = timestep
    spec.option.gravity = [0.0, 0.0, gravity]
    return spec


def rotvec_quat(rv: np.ndarray) -> np.ndarray:
    """``(3,)`` rotation vector (rad) -> ``(4,)`` wxyz quaternion."""
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.asarray(rv, float) / angle
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
