"""Shared types of the task simulations: a p-tool as MuJoCo primitives, and a task's contract.

Every task module in :mod:`sims_mjx.tasks` follows :class:`TaskModule`; the engines
(:mod:`sims_mjx._engines`) and :func:`sims_mjx.simulate` only rely on that contract, so
one scene definition runs unchanged on MJX and on MuJoCo C ``rollout``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import mujoco
import numpy as np

__all__ = ["ToolGeometry", "TaskModule", "Measurement"]


class ToolGeometry(NamedTuple):
    """A p-tool as a fixed number ``G`` of MuJoCo primitives, in the *task frame*.

    Task frame (TASKS.md, "Orientation for the task"): the action part's local z axis
    lies along the task's action vector; the grasp->action vector, projected on the
    plane normal to it, points along the task's centres direction; the origin is the
    grasp centre. Lengths in metres, mass in kg. Only ``SPHERE``, ``CAPSULE`` and
    ``BOX`` geoms are used (cheap in MJX, and they collide with everything).
    Padding geoms (``active == False``) keep the model signature fixed: give them
    ``contype = conaffinity = 0``, mass 0 and a tiny size.
    """

    geom_type: np.ndarray  # (G,) int, mujoco.mjtGeom values
    size: np.ndarray  # (G, 3) MuJoCo geom size (half-lengths / radii), m
    pos: np.ndarray  # (G, 3) m, task frame
    quat: np.ndarray  # (G, 4) wxyz, task frame
    active: np.ndarray  # (G,) bool
    part: np.ndarray  # (G,) int, 0 = grasp part, 1 = action part
    mass: float  # kg, the p-tool's mass
    com: np.ndarray  # (3,) m, centre of mass, task frame (SQ formulas, not the primitives)
    inertia: np.ndarray  # (3, 3) kg m^2 about ``com``, task frame (SQ formulas)
    action_centre: np.ndarray  # (3,) m, task frame (grasp centre is the origin)
    action_axes: np.ndarray  # (3, 3) columns = action part's local x, y, z in the task frame
    action_scale: np.ndarray  # (3,) m, action part's a1 a2 a3
    grasp_axes: np.ndarray  # (3, 3) columns = grasp part's local axes in the task frame
    grasp_scale: np.ndarray  # (3,) m
    lower: np.ndarray  # (3,) m, lower corner of the active geoms' bounding box, task frame
    upper: np.ndarray  # (3,) m, upper corner
    action_paraboloid: bool = False  # the action part is a superparaboloid (a concave head)


class Measurement(NamedTuple):
    """One run's result: the task's real-valued output, and why it failed (or '')."""

    output: float  # the task's measurement (units per TASKS.md); NaN when failed
    failed: bool
    reason: str  # '' | 'no contact' | 'nan' | 'blow-up' | 'timeout' | ...


class TaskModule(Protocol):
    """What every ``sims_mjx.tasks.<task>`` module provides (module-level names).

    - ``NAME``: the task name (``hammering_nail`` ...).
    - ``N_TOOL_GEOMS``: ``G`` for :func:`sims_mjx.tool_geometry` for this task.
    - ``TIMESTEP`` (s), ``N_STEPS`` (steps per run), ``RECORD_EVERY`` (record the state
      every this many steps; ``N_STEPS`` is a multiple of it).
    - ``THRESHOLDS``: three increasing output thresholds for categories 1..4.
    - ``build_spec(tool, perturbation) -> mujoco.MjSpec``: the whole scene (task object,
      supports, elbow/actuators, the tool placed from its geometry). ``perturbation`` is
      ``(6,)``: tool pose offset (dx, dy, dz m; rx, ry, rz rad), zeros for the nominal run.
      The compiled model's structure (nq, nv, nu, ngeom, geom types per slot, sensors)
      must not depend on the tool, so thousands of tools batch without recompiling.
    - ``controls(model) -> (N_STEPS, nu)``: the fixed open-loop control schedule.
    - optional ``run_steps(model) -> int``: where a run's length depends on the tool, its
      steps (a multiple of ``RECORD_EVERY``, at most ``N_STEPS``); without it every run
      lasts ``N_STEPS``. MuJoCo C stops there; MJX runs on and the records are cut.
    - ``measure(model, qpos, qvel, sensordata) -> Measurement`` from the recorded
      trajectory, arrays ``(T, nq)``, ``(T, nv)``, ``(T, nsensordata)`` with
      ``T = run_steps // RECORD_EVERY + 1`` (row 0 = initial state, after ``mj_forward``).
      Numpy only; NaN or blown-up states must give ``failed=True``.
    """

    NAME: str
    N_TOOL_GEOMS: int
    TIMESTEP: float
    N_STEPS: int
    RECORD_EVERY: int
    THRESHOLDS: tuple[float, float, float]

    def build_spec(self, tool: ToolGeometry, perturbation: np.ndarray) -> mujoco.MjSpec: ...

    def controls(self, model: mujoco.MjModel) -> np.ndarray: ...

    def measure(
        self, model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray
    ) -> Measurement: ...
