"""Pieces every task scene shares: input checks, a fresh spec with the task's physics, pose offsets."""

from __future__ import annotations

import mujoco
import numpy as np

from .._types import ToolGeometry

__all__ = ["box_corners", "checked_perturbation", "new_spec", "quat_mat", "rotvec_quat"]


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
    """An empty ``MjSpec`` named ``name`` with timestep (s) and vertical gravity (m/s^2) set.

    Angles (joint ranges) are in radians: MJCF's default unit is degrees, which once made
    the pancake's 0.8 rad hinge limit 0.8 degrees (a rigid pancake)."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.modelname = name
    spec.option.timestep = timestep
    spec.option.gravity = [0.0, 0.0, gravity]
    return spec


def clock_went_back(model: mujoco.MjModel, sensordata: np.ndarray) -> bool:
    """Whether the ``clock`` sensor in ``sensordata (T, nsensordata)`` shows an auto-reset.

    MuJoCo C silently resets a diverged run to its initial state, so its time goes back or
    stalls between records. Only the first two records may read the same time: sensors
    are computed before time advances, so with a record after every step the first
    step's reads the initial 0.
    """
    clock = np.asarray(sensordata)[:, model.sensor("clock").adr[0]]
    d = np.diff(clock)
    return bool(np.any(d[:1] < 0) or np.any(d[1:] <= 0))


def enable_sleep(spec: mujoco.MjSpec, tolerance: float) -> None:
    """Turn on MuJoCo C's sleeping: a tree whose speed stays below ``tolerance`` (m/s) is
    frozen until something awake touches it. MJX accepts the flag and simulates every tree."""
    spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    spec.option.sleep_tolerance = float(tolerance)


def rot_y(a: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``a`` rad about y."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``a`` rad about z."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_xyz(r: np.ndarray) -> np.ndarray:
    """Rotation ``Rz Ry Rx`` from angles ``(rx, ry, rz)`` (rad)."""
    cx, sx = np.cos(r[0]), np.sin(r[0])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    return rot_z(r[2]) @ rot_y(r[1]) @ Rx


def mat_quat(R: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation -> ``(4,)`` wxyz quaternion (MuJoCo's ``mju_mat2Quat``)."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(-1))
    return q


def rotvec_quat(rv: np.ndarray) -> np.ndarray:
    """``(3,)`` rotation vector (rad) -> ``(4,)`` wxyz quaternion."""
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.asarray(rv, float) / angle
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def quat_mat(q: np.ndarray) -> np.ndarray:
    """``(4,)`` wxyz quaternion -> ``(3, 3)`` rotation matrix."""
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, float))
    return m.reshape(3, 3)


def box_corners(tool: ToolGeometry) -> np.ndarray:
    """``(8, 3)`` corners of the bounding box of the tool's active geoms (task frame, m)."""
    return np.array([[x, y, z] for x in (tool.lower[0], tool.upper[0]) for y in (tool.lower[1], tool.upper[1])
                     for z in (tool.lower[2], tool.upper[2])])
