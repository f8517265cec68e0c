"""rolling_dough: roll the tool over a grid of raised dough elements (TASKS.md, rolling_dough).

Scene (world frame, metres; the table top is the plane ``z = 0``, not the original's
0.775, since only relative heights matter):

- Dough: a clean ``GRID x GRID`` grid of ``ELEMENT_SIZE`` boxes (15 x 15 x 10 mm,
  ``ELEMENT_MASS``), the grid's leading edge at ``x = DOUGH_X0``, centred on ``y = 0``.
  Each element sits on its own vertical slide joint (damping ``ELEMENT_DAMPING``,
  Coulomb friction ``ELEMENT_FRICTIONLOSS``). The *flattened level* is an element top
  flush with the table (the dough lies in a recess; joint lower limit). Initial tops
  are ``U(ELEMENT_RISE)`` above it, drawn once from the fixed ``HEIGHT_SEED``, so every
  run and every tool meets the same dough. Elements collide only with the tool (not
  with each other, not with the table).
- Tool: free (a free joint). The task frame (action axis along world +y, grasp->action
  direction along (1, 0, -1)/sqrt(2)) is used as is; the tool rests on the table
  (lowest point ``REST_GAP`` above it), its action centre at ``y = 0`` and its leading
  point ``APPROACH`` before the dough. The tool collides with the table and the dough.

Motion (open loop; replaces the original's state-dependent rules):

- Spin: a velocity servo (gain ``SPIN_KV``, no torque limit) on the
  free joint's rotation about the tool's local y axis (= the action axis = world y),
  target ``SPIN_RATE`` for the whole run (braking a jammed tool at once kicks it
  through the dough, so there is no stop). Friction with table and
  dough turns the spin into rolling along +x. The original's drop from 15 to 10 rad/s
  once the dough is touched is dropped: one constant rate.
- Push: a constant ``PUSH_FORCE`` downwards on the tool (a motor on the free joint's
  world-z translation) for the whole run, instead of "after touching the dough push
  down with 100 N": before the dough it only presses the tool on the table, which adds
  rolling traction.
- No "stop after 0.4 m": the run lasts ``N_STEPS * TIMESTEP`` s, long enough for a slow
  roller to cross the dough; a tool that has left the dough no longer changes it.
  ``integrator = implicitfast`` keeps the velocity servo stable for any tool inertia.

Measurement: heights ``h_i`` (m) of the element tops above the flattened level at the
end, ``score = clip(10 - 1000 * ((mean(h) - 0.003) + 100 * var(h)), 0, 10)`` (the
original's formula, ``sum`` over its 100 elements written as ``100 * var`` so it does
not depend on the grid size): 10 = flattened, ~2.2 untouched. A run fails on NaN or an
auto-reset (the clock sensor goes back), on a blow-up (the tool faster than
``BLOWUP_SPEED``, or further between two records than that speed allows), or when no
element moved by ``CONTACT_DEPTH`` ("no contact").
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
    "initial_heights",
    "build_spec",
    "controls",
    "measure",
    "score",
]

# ----------------------------------------------------------------------------- constants
NAME = "rolling_dough"
#: Primitives per tool (S1's ``tool_geometry(vector, NAME, N_TOOL_GEOMS)``).
N_TOOL_GEOMS = 12
TIMESTEP = 0.002  # s
N_STEPS = 1000  # 2 s
RECORD_EVERY = 50
#: Provisional category thresholds on this simulator's score (original: 5.275 / 6.822 / 8.113).
THRESHOLDS = (4.0, 6.0, 8.0)

GRAVITY = -9.8  # m/s^2
GRID = 10  # elements per side
ELEMENT_SIZE = (0.015, 0.015, 0.010)  # m, full sizes x y z
ELEMENT_MASS = 0.01  # kg
ELEMENT_DAMPING = 1.0  # N s/m
ELEMENT_FRICTIONLOSS = 5.0  # N
ELEMENT_RISE = (0.005, 0.015)  # m, initial top above the flattened level, uniform
ELEMENT_RISE_MAX = 0.005  # m, how far above its start an element may be lifted
HEIGHT_SEED = 20250611
DOUGH_X0 = 0.0  # m, leading edge of the dough
DOUGH_FRICTION = 2.0
TABLE_FRICTION = 1.0
TOOL_FRICTION = 1.0
#: Contact solref (timeconst s, dampratio) of every geom: stiff (2 x TIMESTEP), else a
#: 40 g fork under the 100 N push sinks ~3 cm into the table (MuJoCo's contact softness
#: scales with the acceleration the contact must resist).
CONTACT_SOLREF = (0.004, 1.0)
#: m, tool's leading point to the dough at the start (original 0.1 m: shortened so a
#: pencil-thin roller, 15 rad/s x 3.5 mm = 5 cm/s, reaches the dough in the run).
APPROACH = 0.02
REST_GAP = 0.001  # m, tool's lowest point above the table at the start
SPIN_RATE = 15.0  # rad/s about +y
#: N m s/rad; with ``implicitfast`` the servo is unconditionally stable and, for any
#: tool inertia (<< ``SPIN_KV * TIMESTEP``), sets the spin rate within a step: the
#: original set the spin rate directly. No torque limit: a saturated servo is applied
#: explicitly and explodes on thin tools (inertia ~1e-6 kg m^2).
SPIN_KV = 2.0
#: N m s/rad: velocity servos at 0 on the tool's rotation about its local x and z keep
#: the action axis along world y (the original set the tool's angular velocity directly;
#: without them a bottle, a rolling cone, curves off the dough).
STEADY_KV = 20.0
#: kg m^2 (and kg): armature on the tool's free joint, a floor under thin tools' inertia
#: about their long axis (~1e-6 kg m^2), which is unstable under the 100 N push.
FREE_ARMATURE = 1e-5
PUSH_FORCE = 100.0  # N, downwards
CONTACT_DEPTH = 0.0005  # m, an element pushed this far was touched
BLOWUP_SPEED = 30.0  # m/s
#: m between two records (``RECORD_EVERY`` steps apart): more than ``BLOWUP_SPEED`` allows
#: is a blow-up (a jump the recorded velocities may miss). Until scene version 4 the limit
#: was 3 m of travel from the start, which a wide flat tool (a plate, a pan) rolling away
#: on its rim like a wheel, at 3-4 m/s, passes within the run: 55 of the 1564 reference
#: p-tools (all 3 runs) read as blow-ups and 10 ToolWeb tools had no score, while none of
#: them was near the speed limit.
BLOWUP_STEP = BLOWUP_SPEED * RECORD_EVERY * TIMESTEP
#: Newton iterations (and line-search iterations). The tool's first landing (the 100 N
#: push drives a 40 g fork into the table at ~5 m/s within 2 steps) needs 5-6 Newton
#: iterations; capped at 4, the unconverged solve depended on each engine's solver
#: details, so MJX and C diverged by ~3 cm within 100 steps and a fork's score jumped
#: between 0 and 8 under 2 mm pose jitter. 10 converges every step (results identical to
#: 100 iterations) at no measurable cost in C: Newton stops at ``tolerance`` first.
SOLVER_ITERATIONS = 10
LS_ITERATIONS = 6
#: m/s: MuJoCo C puts a tree (here each dough element, alone on its slide) to sleep once
#: its speed stays below this, and wakes it when the tool touches it. Elements the tool is
#: not pressing are frozen by their friction loss anyway, so sleeping changes scores by
#: <= 0.002 (of 10; 40 reference p-tools, 5e-4 on average) and runs a rollout 1.96x
#: faster (single thread). MJX accepts the flag and ignores it.
SLEEP_TOLERANCE = 1e-4
#: Bumped when the scene or the measurement changes (labels of another version are not resumed).
#: 2: ``SOLVER_ITERATIONS`` 4 -> 10. 3: sleeping (``SLEEP_TOLERANCE``). 4: a blow-up is a
#: record-to-record jump beyond ``BLOWUP_SPEED`` (was 3 m of travel from the start).
SCENE_VERSION = 4
REFERENCE_COUNT = 100  # the original's element count (sum of squares -> count * variance)

# MuJoCo collision bits: the tool has contype TOOL_BIT, the world/objects conaffinity TOOL_BIT.
_TOOL_BIT = 1
_TOOL_BODY = "tool"
_TOOL_JOINT = "tool_free"


def initial_heights() -> np.ndarray:
    """``(GRID, GRID)`` m: each element's initial top above the flattened level (fixed seed)."""
    rng = np.random.default_rng(HEIGHT_SEED)
    return rng.uniform(*ELEMENT_RISE, size=(GRID, GRID))


def _element_centre(i: int, j: int) -> tuple[float, float]:
    sx, sy, _ = ELEMENT_SIZE
    return DOUGH_X0 + (i + 0.5) * sx, (j - 0.5 * (GRID - 1)) * sy


def _placed_pose(tool: ToolGeometry, perturbation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool body position ``(3,)`` and quaternion ``(4,)`` at the start (see module docstring)."""
    p = np.asarray(perturbation, float).reshape(6)
    quat = rotvec_quat(p[3:])
    R = quat_mat(quat)
    rc = box_corners(tool) @ R.T
    pos = np.array([
        DOUGH_X0 - APPROACH - rc[:, 0].max(),
        -(R @ np.asarray(tool.action_centre, float))[1],
        REST_GAP - rc[:, 2].min(),
    ]) + p[:3]
    return pos, quat


def build_spec(tool: ToolGeometry, perturbation: np.ndarray | None = None) -> mujoco.MjSpec:
    """The whole scene for one tool as an uncompiled ``mujoco.MjSpec``.

    Args:
      tool: the p-tool as ``N_TOOL_GEOMS`` primitives in the rolling_dough task frame.
      perturbation: ``(6,)`` tool pose offset ``(dx, dy, dz m, rx, ry, rz rad)`` (a
        rotation vector about the grasp centre), ``None`` = zeros.
    """
    perturbation = checked_perturbation(NAME, N_TOOL_GEOMS, tool, perturbation)

    spec = new_spec(NAME, TIMESTEP, GRAVITY)
    opt = spec.option
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.iterations = SOLVER_ITERATIONS
    opt.ls_iterations = LS_ITERATIONS
    opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    enable_sleep(spec, SLEEP_TOLERANCE)

    table = spec.worldbody.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_PLANE
    table.size = [2.0, 2.0, 0.1]
    table.contype = 0
    table.conaffinity = _TOOL_BIT
    table.friction = [TABLE_FRICTION, 0.005, 0.0001]
    table.solref = list(CONTACT_SOLREF)

    sx, sy, sz = ELEMENT_SIZE
    heights = initial_heights()
    for i in range(GRID):
        for j in range(GRID):
            x, y = _element_centre(i, j)
            h0 = float(heights[i, j])
            b = spec.worldbody.add_body()
            b.name = f"dough_{i}_{j}"
            b.pos = [x, y, h0 - sz / 2]
            b.gravcomp = 1.0  # weight 0.1 N << friction 5 N; without it the soft dry friction creeps
            jt = b.add_joint()
            jt.name = f"dough_{i}_{j}"
            jt.type = mujoco.mjtJoint.mjJNT_SLIDE
            jt.axis = [0.0, 0.0, 1.0]
            jt.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            jt.range = [-h0, ELEMENT_RISE_MAX]
            jt.damping = [ELEMENT_DAMPING, 0.0, 0.0]
            jt.frictionloss = ELEMENT_FRICTIONLOSS
            g = b.add_geom()
            g.type = mujoco.mjtGeom.mjGEOM_BOX
            g.size = [sx / 2, sy / 2, sz / 2]
            g.mass = ELEMENT_MASS
            g.contype = 0
            g.conaffinity = _TOOL_BIT
            g.friction = [DOUGH_FRICTION, 0.005, 0.0001]
            g.rgba = [0.95, 0.85, 0.6, 1.0]
            g.solref = list(CONTACT_SOLREF)

    pos, quat = _placed_pose(tool, perturbation)
    tb = attach_tool(spec.worldbody, tool, name=_TOOL_BODY, pos=pos, quat=quat, contype=_TOOL_BIT, conaffinity=0,
                     friction=(TOOL_FRICTION, 0.005, 0.0001), solref=CONTACT_SOLREF)
    fj = tb.add_freejoint()
    fj.name = _TOOL_JOINT
    fj.armature = FREE_ARMATURE

    spin = spec.add_actuator()
    spin.name = "spin"
    spin.target = _TOOL_JOINT
    spin.trntype = mujoco.mjtTrn.mjTRN_JOINT
    spin.set_to_velocity(kv=SPIN_KV)
    spin.gear = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0]  # free joint: rotation about the body's local y
    spin.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    spin.ctrlrange = [-2 * SPIN_RATE, 2 * SPIN_RATE]

    for axis, gear in (("x", [0, 0, 0, 1.0, 0, 0]), ("z", [0, 0, 0, 0, 0, 1.0])):
        damp = spec.add_actuator()
        damp.name = f"steady_{axis}"
        damp.target = _TOOL_JOINT
        damp.trntype = mujoco.mjtTrn.mjTRN_JOINT
        damp.set_to_velocity(kv=STEADY_KV)
        damp.gear = gear  # rotation about the tool's local x / z, target 0
        damp.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        damp.ctrlrange = [-1.0, 1.0]

    push = spec.add_actuator()
    push.name = "push"
    push.target = _TOOL_JOINT
    push.trntype = mujoco.mjtTrn.mjTRN_JOINT
    push.set_to_motor()
    push.gear = [0.0, 0.0, PUSH_FORCE, 0.0, 0.0, 0.0]  # world z; ctrl -1 = PUSH_FORCE downwards
    push.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    push.ctrlrange = [-1.0, 1.0]
    # MuJoCo C silently resets a diverged run to its initial state (MJX cannot disable
    # that); a clock that goes back reveals it.
    spec.add_sensor(name="clock", type=mujoco.mjtSensor.mjSENS_CLOCK)
    return spec


def controls(model: mujoco.MjModel) -> np.ndarray:
    """``(N_STEPS, 4)`` open-loop controls: ``[spin target rad/s, steady x, steady z (0),
    push (-1 = PUSH_FORCE down)]``."""
    if model.nu != 4:
        raise ValueError(f"{NAME} model must have 4 actuators (spin, steady_x, steady_z, push), got nu={model.nu}")
    u = np.zeros((N_STEPS, 4))
    u[:, 0] = SPIN_RATE
    u[:, 3] = -1.0
    return u


def _dough_qposadr(model: mujoco.MjModel) -> np.ndarray:
    return np.array([model.joint(f"dough_{i}_{j}").qposadr[0] for i in range(GRID) for j in range(GRID)])


def score(heights: np.ndarray) -> float:
    """The flattening score of element top heights ``(..., n)`` m above the flattened level (10 = flat)."""
    h = np.asarray(heights, float).reshape(-1)
    raw = 10.0 - 1000.0 * ((h.mean() - 0.003) + REFERENCE_COUNT * h.var())
    return float(np.clip(raw, 0.0, 10.0))


def measure(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> Measurement:
    """The score from ``qpos (T, nq)``, ``qvel (T, nv)``, ``sensordata (T, nsensordata)`` (clock only)."""
    qpos = np.asarray(qpos, float)
    qvel = np.asarray(qvel, float)
    sensordata = np.asarray(sensordata, float)
    if not (np.isfinite(qpos).all() and np.isfinite(qvel).all() and np.isfinite(sensordata).all()):
        return Measurement(float("nan"), True, "nan")
    if clock_went_back(model, sensordata):
        return Measurement(float("nan"), True, "nan")
    fj = model.joint(_TOOL_JOINT)
    pa, va = fj.qposadr[0], fj.dofadr[0]
    step = np.linalg.norm(np.diff(qpos[:, pa:pa + 3], axis=0), axis=1)
    speed = np.linalg.norm(qvel[:, va:va + 3], axis=1)
    if step.max(initial=0.0) > BLOWUP_STEP or speed.max() > BLOWUP_SPEED:
        return Measurement(float("nan"), True, "blow-up")
    adr = _dough_qposadr(model)
    q = qpos[:, adr]  # (T, n) m, element offset from its start
    if np.abs(q - q[0]).max() < CONTACT_DEPTH:
        return Measurement(float("nan"), True, "no contact")
    h = initial_heights().reshape(-1) + q[-1]
    return Measurement(score(h), False, "")
