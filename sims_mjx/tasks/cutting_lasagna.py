"""cutting_lasagna: drive the tool through a block of lasagne elements (TASKS.md, cutting_lasagna).

Scene (world frame, metres; table top at ``z = 0``):

- Lasagne: ``GRID x GRID`` columns at ``PITCH`` (10 mm) centre spacing, leading edge at
  ``x = LASAGNE_X0``, centred on ``y = 0``. The original's two stacked spheres (r 10 mm,
  10 mm apart, neighbours overlapping) per column become *one* body per column: a
  vertical capsule (radius ``COLUMN_RADIUS``, sphere centres at 10 and 20 mm, so it
  spans z = 0..30 mm) on two horizontal slide joints (x, y) with viscous damping
  ``COLUMN_DAMPING`` and mass ``COLUMN_MASS``. The original's upper-on-lower vertical
  prismatic joint and its 0.1-friction table contact are dropped: 200 free spheres
  become 200 slide DOFs, no table contacts, no gravity load. Columns collide only with
  the tool, never with each other (as in the original), so a blunt tool shoves the ones
  it meets while a thin blade wedges its way between them, pushing its two neighbour
  rows aside by a few mm.
- Tool: on the "elbow", a prismatic joint along world x. The task frame (action axis
  = blade normal along world y, grasp->action down) is used as is; the tool's lowest
  point ``REST_GAP`` above the table, its action centre at ``y = 0``, its leading point
  ``APPROACH`` (0.15 m) before the lasagne.

Motion (open loop): a position servo (``SERVO_KP``, critically damped, force limit
``SERVO_FORCE``) on the elbow follows a fixed ramp: ``FAST_SPEED`` (0.5 m/s) over the
approach, then ``SLOW_SPEED`` (0.25 m/s) through the lasagne until ``TRAVEL`` (0.4 m) of
travel, then holds. Because every tool starts with its leading point at the same
distance, the speed change happens at first contact for every tool, which is the
original's "while touching the lasagne move at 0.25 m/s". The original's 5 N resisting
force is dropped (the servo tracks its ramp regardless).

Measurement: ``d_i`` = horizontal displacement (m) of column ``i`` at the end;
``score = max(0, 1 - median(d_i | d_i >= 1 mm)) * (1 - fraction(d_i >= 5 cm))`` in
[0, 1] (the original's formula, its ``median(d_i >= 1 mm)`` read as the median of the
displacements of at least 1 mm, 0 if none): ~1 for a clean cut, ~0 when the whole block
is shoved. Fails on NaN / an auto-reset (the clock sensor goes back), a blow-up (a
column beyond ``BLOWUP_DISTANCE``), or no column moved by ``CONTACT_DEPTH``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .._geometry import attach_tool
from .._types import Measurement, ToolGeometry
from ._common import box_corners, checked_perturbation, clock_went_back, enable_sleep, new_spec, quat_mat, rotvec_quat

__all__ = [
    "NAME",
    "N_TOOL_GEOMS",
    "TIMESTEP",
    "N_STEPS",
    "RECORD_EVERY",
    "THRESHOLDS",
    "GRID",
    "build_spec",
    "controls",
    "elbow_target",
    "measure",
    "score",
]

# ----------------------------------------------------------------------------- constants
NAME = "cutting_lasagna"
N_TOOL_GEOMS = 12
TIMESTEP = 0.002  # s
N_STEPS = 700  # 1.4 s: 0.3 s approach, 1.0 s through, 0.1 s hold
RECORD_EVERY = 50
#: Provisional category thresholds on this simulator's score (original: 0.7933 / 0.8306 / 0.8911).
THRESHOLDS = (0.5, 0.7, 0.85)

GRAVITY = -9.8  # m/s^2
GRID = 10
PITCH = 0.010  # m, column centre spacing
COLUMN_RADIUS = 0.010  # m
COLUMN_SPHERES_Z = (0.010, 0.020)  # m, centres of the original's two spheres
COLUMN_MASS = 0.02  # kg (two 0.01 kg spheres)
COLUMN_DAMPING = 2.0  # N s/m per slide joint
LASAGNE_X0 = 0.0  # m, leading edge
COLUMN_FRICTION = 0.1
TOOL_FRICTION = 0.1
#: Tool<->column contacts are frictionless (condim 1: one constraint row instead of four;
#: the original's friction was 0.1): a blunt tool shoving the whole block makes ~100
#: contacts at once, the scene's cost.
CONDIM = 1
#: CG iterations. With friction (condim 3), Newton x 4 failed to converge when a blunt
#: tool shoves ~100 light columns at once (the tool was kicked back 1 m); frictionless
#: CG x 10 tracks the ramp to 2 cm at ~2x the speed of Newton.
SOLVER_ITERATIONS = 10
#: m/s: MuJoCo C puts a column (its own tree) to sleep once its speed stays below this and
#: wakes it when the tool touches it; untouched columns are at rest, so scores change by
#: <= 3e-7 (40 reference p-tools) and a rollout runs 1.07x faster (single thread). MJX
#: accepts the flag and ignores it.
SLEEP_TOLERANCE = 1e-4
#: Bumped when the scene or the measurement changes (labels of another version are not resumed).
#: 2: sleeping (``SLEEP_TOLERANCE``).
SCENE_VERSION = 2
APPROACH = 0.15  # m
REST_GAP = 0.001  # m
FAST_SPEED = 0.5  # m/s
SLOW_SPEED = 0.25  # m/s
TRAVEL = 0.4  # m
SERVO_KP = 4000.0  # N/m
SERVO_FORCE = 200.0  # N
MOVED = 0.001  # m
SHOVED = 0.05  # m
CONTACT_DEPTH = 0.0005  # m
BLOWUP_DISTANCE = 1.0  # m

_TOOL_BIT = 1
_TOOL_BODY = "tool"
_ELBOW = "elbow"


def elbow_target(t: np.ndarray) -> np.ndarray:
    """Elbow displacement (m) along +x at times ``t`` (s), the fixed ramp of the module docstring."""
    t = np.asarray(t, float)
    t1 = APPROACH / FAST_SPEED
    x = np.where(t < t1, FAST_SPEED * t, np.minimum(APPROACH + SLOW_SPEED * (t - t1), TRAVEL))
    return np.maximum(x, 0.0)


def build_spec(tool: ToolGeometry, perturbation: np.ndarray | None = None) -> mujoco.MjSpec:
    """The whole scene for one tool as an uncompiled ``mujoco.MjSpec``.

    Args:
      tool: ``N_TOOL_GEOMS`` primitives in the cutting_lasagna task frame.
      perturbation: ``(6,)`` tool pose offset ``(dx, dy, dz m, rx, ry, rz rad)``
        (rotation vector about the grasp centre), ``None`` = zeros.
    """
    p = checked_perturbation(NAME, N_TOOL_GEOMS, tool, perturbation)

    spec = new_spec(NAME, TIMESTEP, GRAVITY)
    opt = spec.option
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.solver = mujoco.mjtSolver.mjSOL_CG
    opt.iterations = SOLVER_ITERATIONS
    opt.ls_iterations = 6
    opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    enable_sleep(spec, SLEEP_TOLERANCE)

    # the table is drawn only: nothing touches it (columns slide, the tool is above it)
    spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1.0, 1.0, 0.1], contype=0,
                            conaffinity=0, rgba=[0.5, 0.5, 0.5, 1])
    zc = 0.5 * (COLUMN_SPHERES_Z[0] + COLUMN_SPHERES_Z[1])
    half = 0.5 * (COLUMN_SPHERES_Z[1] - COLUMN_SPHERES_Z[0])
    for i in range(GRID):
        for j in range(GRID):
            b = spec.worldbody.add_body(name=f"col_{i}_{j}",
                                        pos=[LASAGNE_X0 + COLUMN_RADIUS + i * PITCH, (j - 0.5 * (GRID - 1)) * PITCH, zc])
            for axis, vec in (("x", [1.0, 0, 0]), ("y", [0, 1.0, 0])):
                jt = b.add_joint(name=f"col_{i}_{j}_{axis}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=vec)
                jt.damping = [COLUMN_DAMPING, 0.0, 0.0]
            b.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[COLUMN_RADIUS, half, 0], mass=COLUMN_MASS,
                       contype=0, conaffinity=_TOOL_BIT, condim=CONDIM, friction=[COLUMN_FRICTION, 0.005, 0.0001],
                       rgba=[0.9, 0.6, 0.3, 1])

    quat = rotvec_quat(p[3:])
    R = quat_mat(quat)
    rc = box_corners(tool) @ R.T
    start = np.array([LASAGNE_X0 - APPROACH - rc[:, 0].max(), -(R @ tool.action_centre)[1],
                      REST_GAP - rc[:, 2].min()]) + p[:3]
    elbow = spec.worldbody.add_body(name=_ELBOW, pos=list(start - np.array([0.3, 0.0, 0.0])))
    elbow.add_joint(name=_ELBOW, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1.0, 0.0, 0.0])
    elbow.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0], mass=0.1, contype=0, conaffinity=0,
                   rgba=[0.3, 0.3, 0.3, 1])
    attach_tool(elbow, tool, name=_TOOL_BODY, pos=[0.3, 0.0, 0.0], quat=quat, contype=_TOOL_BIT, conaffinity=0,
                friction=(TOOL_FRICTION, 0.005, 0.0001), condim=CONDIM)

    act = spec.add_actuator(name="elbow", target=_ELBOW, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=SERVO_KP, dampratio=1.0)
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-SERVO_FORCE, SERVO_FORCE]
    spec.add_sensor(name="clock", type=mujoco.mjtSensor.mjSENS_CLOCK)
    return spec


def controls(model: mujoco.MjModel) -> np.ndarray:
    """``(N_STEPS, 1)`` elbow position targets (m, along +x from the start)."""
    if model.nu != 1:
        raise ValueError(f"{NAME} model must have 1 actuator (elbow), got nu={model.nu}")
    t = (np.arange(N_STEPS) + 1) * TIMESTEP
    return elbow_target(t)[:, None]


def score(displacement: np.ndarray) -> float:
    """Cutting score of column displacements ``(n,)`` m (1 = clean cut, 0 = all shoved)."""
    d = np.asarray(displacement, float).reshape(-1)
    moved = d[d >= MOVED]
    med = float(np.median(moved)) if moved.size else 0.0
    return float(max(0.0, 1.0 - med) * (1.0 - np.mean(d >= SHOVED)))


def _column_adr(model: mujoco.MjModel) -> np.ndarray:
    """``(GRID * GRID, 2)`` qpos addresses of the columns' x and y slides."""
    return np.array([[model.joint(f"col_{i}_{j}_{a}").qposadr[0] for a in "xy"]
                     for i in range(GRID) for j in range(GRID)])


def measure(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> Measurement:
    """The score from ``qpos (T, nq)``, ``qvel (T, nv)``, ``sensordata (T, nsensordata)``."""
    qpos = np.asarray(qpos, float)
    if not (np.isfinite(qpos).all() and np.isfinite(qvel).all() and np.isfinite(sensordata).all()):
        return Measurement(float("nan"), True, "nan")
    if clock_went_back(model, sensordata):
        return Measurement(float("nan"), True, "nan")
    adr = _column_adr(model)
    disp = np.linalg.norm(qpos[:, adr], axis=2)  # (T, n) m, columns start at qpos 0
    if disp.max() > BLOWUP_DISTANCE:
        return Measurement(float("nan"), True, "blow-up")
    if disp.max() < CONTACT_DEPTH:
        return Measurement(float("nan"), True, "no contact")
    return Measurement(score(disp[-1]), False, "")
