"""lifting_pancake: slide the tool under a soft pancake, lift it; output = a flatness/height score in [0, 3].

Scene (TASKS.md, no table): a support box 0.11 x 0.205 x 0.10 m (top at z = 0.1) carrying
the pancake, a stop box behind it (top 0.15 m), two side walls (inner faces at
y = +-0.105). Pancake: a centre sphere (r 10 mm, 0.03 kg) and a closed, evenly spaced
ring of 12 spheres (r 10 mm, 0.15 kg each) at 40 mm, each hinged to the centre about
its tangent axis (a light spring keeps it together), soft contacts.

Placement: the tool hangs 0.3 m below a two-slide "elbow" (x then z), pitched pi/20 so
the blade tip dips; the lowest point of its action part just above the support top,
its foremost point 0.1 m in front of the pancake's edge.

Open-loop control (what replaces "slide until the stop box, then lift"): position
servos follow a fixed reference per tool (:func:`controls`): +x at 0.1 m/s over the
known distance from the start to the stop box (the placement fixes it), then +z at
``0.25 sqrt(0.2 / m_tool)`` m/s (clamped) for 0.15 m, then hold; a run lasts
:func:`run_steps` (until :data:`HOLD_S` after the lift ends) and the output is measured
on its last record. ``N_STEPS`` is the longest run (the slowest lift).

Output: a plane fitted (least squares) to the 12 ring spheres; ``s_angle = 1 +
tilt/(pi/2)``, ``s_n = 2 - (ring spheres within 10 mm of the plane)/12``,
``penalty = max(1, |z_ring - (z_ring_0 + 0.15)| / 0.04)``; score =
``max(0, 4 - s_n s_angle penalty)``. Failure: NaN, blow-up (the pancake flung
``BLOWUP_DIST`` sideways or up; one that fell off the support is scored), or the
pancake never moved (no contact).

Collisions: tool <-> pancake, tool <-> stop box, pancake <-> supports (bits below).
"""

from __future__ import annotations

import mujoco
import numpy as np

from .._geometry import attach_tool
from .._types import Measurement, ToolGeometry
from ._common import mat_quat, new_spec, quat_mat, rot_xyz, rot_y

__all__ = ["NAME", "N_TOOL_GEOMS", "TIMESTEP", "N_STEPS", "RECORD_EVERY", "THRESHOLDS", "build_spec",
           "controls", "run_steps", "measure", "lift_speed"]

# ---------------------------------------------------------------------- scene constants
NAME = "lifting_pancake"
N_TOOL_GEOMS = 16
TIMESTEP = 0.002  # s
N_STEPS = 2800  # 5.6 s, the longest run: slide 2.03 s, lift <= 2.5 s, hold 1 s
RECORD_EVERY = 20
#: Bumped when the scene or the measurement changes (labels of another version are not resumed).
#: 2: the hinge limit is 0.8 rad as meant (it compiled as 0.8 degrees: a rigid pancake).
#: 3: a run ends :data:`HOLD_S` after the lift (:func:`run_steps`), not at ``N_STEPS``.
#: 4: a pancake that fell off (down past the support: there is no floor) is scored, not a blow-up.
SCENE_VERSION = 4
#: Provisional category thresholds (score in [0, 3]); original 0.565 / 2 / 2.6468. Calibrated later.
THRESHOLDS = (0.565, 2.0, 2.6468)

GRAVITY = -9.8
SUPPORT_HALF = (0.055, 0.1025, 0.05)  # m, top at z = 0.1, centred at x = 0
STOP_HALF = (0.02, 0.1025, 0.075)  # m, top at 0.15, front face at the support's back face
WALL_HALF = (0.1, 0.075, 0.06)  # m
WALL_INNER_Y = 0.105  # m
STOP_FRICTION = 1.0
PANCAKE_R = 0.01  # m, sphere radius
PANCAKE_RING_R = 0.04  # m
PANCAKE_N_RING = 12
PANCAKE_CENTRE_MASS = 0.03  # kg
PANCAKE_RING_MASS = 0.15  # kg
PANCAKE_HINGE_STIFFNESS = 0.3  # N m/rad
PANCAKE_HINGE_DAMPING = 0.01  # N m s/rad
PANCAKE_HINGE_RANGE = 0.8  # rad
PANCAKE_SOLREF = (-1000.0, -1000.0)  # soft contacts: stiffness N/m, damping N s/m (original ~1000, ~1000)
PANCAKE_FRICTION = 0.5
ARM_LENGTH = 0.3  # m, grasp centre below the elbow
PITCH = np.pi / 20  # rad, blade tip down
CLEARANCE = 0.001  # m, lowest blade point above the support top
START_GAP = 0.1  # m, foremost tool point in front of the pancake edge
STOP_SHORT = 0.002  # m, the reference stops this short of the stop box face
SLIDE_SPEED = 0.1  # m/s
LIFT_HEIGHT = 0.15  # m
LIFT_SPEED_RANGE = (0.06, 0.6)  # m/s clamp of 0.25 sqrt(0.2 / m)
HOLD_S = 1.0  # s
SERVO_KP = 20000.0  # N/m
SLIDE_ARMATURE = 0.5  # kg, the robot's own moving mass (keeps the servo stable for light tools)
NEAR_PLANE = 0.01  # m
#: m from the start, sideways or up (:func:`measure`): a pancake flung that far blew up. One
#: that fell (down: the scene has no floor) was dropped, a result the score rates 0: until
#: scene version 4 the fall read as a blow-up, which failed 14 of the 1564 reference
#: p-tools (spoons and bottles that dropped the pancake in all 3 runs).
BLOWUP_DIST = 1.0
MIN_MOTION = 0.002  # m the pancake must move at some point, else 'no contact'
_TOOL, _PANCAKE, _SUPPORT, _STOP = 1, 2, 4, 8

SUPPORT_TOP = 2 * SUPPORT_HALF[2]
PANCAKE_Z = SUPPORT_TOP + PANCAKE_R
PANCAKE_FRONT = -(PANCAKE_RING_R + PANCAKE_R)  # x of the pancake's front edge
STOP_FACE_X = SUPPORT_HALF[0]


def _geom_corners(tool: ToolGeometry, R: np.ndarray, part: int | None) -> np.ndarray:
    """Corners of the active geoms' boxes (capsules as their bounding boxes), rotated by ``R``."""
    pts = []
    for i in np.nonzero(tool.active & ((tool.part == part) if part is not None else True))[0]:
        Rg = quat_mat(tool.quat[i])
        s = tool.size[i]
        half = s if tool.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX else np.array([s[0], s[0], s[1] + s[0]])
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    pts.append(R @ (tool.pos[i] + Rg @ (half * [sx, sy, sz])))
    return np.array(pts)


def grasp_position(tool: ToolGeometry) -> np.ndarray:
    """World position of the grasp centre at the start (m), from the pitched tool's geometry."""
    R = rot_y(PITCH)
    act = _geom_corners(tool, R, 1)
    every = _geom_corners(tool, R, None)
    z = SUPPORT_TOP + CLEARANCE - act[:, 2].min()
    x = PANCAKE_FRONT - START_GAP - every[:, 0].max()
    return np.array([x, 0.0, z])


def slide_distance() -> float:
    """Travel (m) along +x until the foremost tool point is :data:`STOP_SHORT` from the stop box
    (the same for every tool: the placement puts its foremost point at a fixed start)."""
    return STOP_FACE_X - STOP_SHORT - (PANCAKE_FRONT - START_GAP)


def lift_speed(mass: float) -> float:
    """Lift speed (m/s): ``0.25 sqrt(0.2 / m)``, clamped to :data:`LIFT_SPEED_RANGE`."""
    return float(np.clip(0.25 * np.sqrt(0.2 / max(mass, 1e-6)), *LIFT_SPEED_RANGE))


def _schedule(mass: float) -> tuple[float, float]:
    """``(t_slide s, lift speed m/s)`` of a tool of ``mass`` kg: what :func:`controls` and
    :func:`run_steps` both time the run by."""
    return slide_distance() / SLIDE_SPEED, lift_speed(mass)


def build_spec(tool: ToolGeometry, perturbation: np.ndarray) -> mujoco.MjSpec:
    """The scene for one tool; ``perturbation`` ``(6,)`` offsets the tool in the elbow frame (m, rad)."""
    p = np.asarray(perturbation, float)
    spec = new_spec(NAME, TIMESTEP, GRAVITY)
    o = spec.option
    o.iterations = 10
    o.ls_iterations = 10
    o.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    wb = spec.worldbody
    box = mujoco.mjtGeom.mjGEOM_BOX
    sup = dict(contype=_SUPPORT, conaffinity=_PANCAKE, rgba=[0.5, 0.5, 0.55, 1])
    wb.add_geom(name="support", type=box, size=list(SUPPORT_HALF), pos=[0, 0, SUPPORT_HALF[2]], **sup)
    for sgn in (-1, 1):
        wb.add_geom(name=f"wall{'+' if sgn > 0 else '-'}", type=box, size=list(WALL_HALF),
                    pos=[0, sgn * (WALL_INNER_Y + WALL_HALF[1]), WALL_HALF[2]], **sup)
    wb.add_geom(name="stop", type=box, size=list(STOP_HALF), pos=[STOP_FACE_X + STOP_HALF[0], 0, STOP_HALF[2]],
                contype=_STOP, conaffinity=_TOOL | _PANCAKE, friction=[STOP_FRICTION, 0.005, 0.0001],
                rgba=[0.4, 0.4, 0.45, 1])
    # pancake
    sph = mujoco.mjtGeom.mjGEOM_SPHERE
    pk = dict(contype=_PANCAKE, conaffinity=_TOOL | _SUPPORT | _STOP, solref=list(PANCAKE_SOLREF),
              friction=[PANCAKE_FRICTION, 0.005, 0.0001], rgba=[0.9, 0.75, 0.4, 1])
    centre = wb.add_body(name="pancake", pos=[0, 0, PANCAKE_Z])
    centre.add_freejoint(name="pancake_free")
    centre.add_geom(name="pancake_c", type=sph, size=[PANCAKE_R, 0, 0], mass=PANCAKE_CENTRE_MASS, **pk)
    spec.add_sensor(name="pos_c", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_BODY,
                    objname="pancake")
    for i in range(PANCAKE_N_RING):
        phi = 2 * np.pi * i / PANCAKE_N_RING
        b = centre.add_body(name=f"ring{i}", pos=[PANCAKE_RING_R * np.cos(phi), PANCAKE_RING_R * np.sin(phi), 0])
        b.add_joint(name=f"hinge{i}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[-np.sin(phi), np.cos(phi), 0],
                    pos=[-PANCAKE_RING_R * np.cos(phi) / 2, -PANCAKE_RING_R * np.sin(phi) / 2, 0],
                    stiffness=PANCAKE_HINGE_STIFFNESS, damping=PANCAKE_HINGE_DAMPING,
                    limited=mujoco.mjtLimited.mjLIMITED_TRUE, range=[-PANCAKE_HINGE_RANGE, PANCAKE_HINGE_RANGE])
        b.add_geom(name=f"pancake_r{i}", type=sph, size=[PANCAKE_R, 0, 0], mass=PANCAKE_RING_MASS, **pk)
        spec.add_sensor(name=f"pos_r{i}", type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_BODY,
                        objname=f"ring{i}")
    # elbow: x slide, then z slide, tool hanging below
    g = grasp_position(tool)
    ex = wb.add_body(name="elbow_x", pos=list(g + np.array([0, 0, ARM_LENGTH])))
    ex.add_joint(name="slide_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0], armature=SLIDE_ARMATURE)
    ex.add_geom(type=sph, size=[0.005, 0, 0], mass=0.01, contype=0, conaffinity=0, rgba=[0, 0, 0, 0])
    ez = ex.add_body(name="elbow_z")
    ez.add_joint(name="slide_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], armature=SLIDE_ARMATURE)
    ez.add_geom(type=sph, size=[0.005, 0, 0], mass=0.01, contype=0, conaffinity=0, rgba=[0, 0, 0, 0])
    R = rot_xyz(p[3:6]) @ rot_y(PITCH)
    attach_tool(ez, tool, name="tool", pos=np.array([0, 0, -ARM_LENGTH]) + p[:3], quat=mat_quat(R),
                contype=_TOOL, conaffinity=_PANCAKE | _STOP, friction=(PANCAKE_FRICTION, 0.005, 0.0001))
    m_move = tool.mass + SLIDE_ARMATURE + 0.02
    kv = 2.0 * np.sqrt(SERVO_KP * m_move)
    for j in ("slide_x", "slide_z"):
        a = spec.add_actuator(name=f"servo_{j[-1]}", target=j, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=SERVO_KP, kv=kv)
    # gravity on the tool is carried by the z servo's bias: feed-forward in controls()
    spec.add_sensor(name="tool_z", type=mujoco.mjtSensor.mjSENS_JOINTPOS, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                    objname="slide_z")
    return spec


def controls(model: mujoco.MjModel) -> np.ndarray:
    """``(N_STEPS, 2)`` servo references (m): slide x, then lift z, then hold.

    The z reference carries a gravity feed-forward offset ``-m g / kp`` so the tool
    does not sag by its weight on the servo.
    """
    mass = float(model.body("tool").mass[0])
    m_moving = float(model.body_subtreemass[model.body("elbow_z").id])
    t = TIMESTEP * np.arange(1, N_STEPS + 1)
    t_slide, v = _schedule(mass)
    x = np.minimum(t, t_slide) * SLIDE_SPEED
    z = np.clip(t - t_slide, 0.0, LIFT_HEIGHT / v) * v
    z = z + m_moving * (-GRAVITY) / SERVO_KP
    return np.stack([x, z], 1)


def run_steps(model: mujoco.MjModel) -> int:
    """Steps of this tool's run: the slide, its lift, then :data:`HOLD_S`, rounded up to a
    multiple of ``RECORD_EVERY`` (at most ``N_STEPS``), so the last record is the end of the hold.

    Scene v2 measured every tool at ``N_STEPS``, i.e. a light tool (fast lift) held the
    pancake up to 3.5 s instead of :data:`HOLD_S`.
    """
    t_slide, v = _schedule(float(model.body("tool").mass[0]))
    t_end = t_slide + LIFT_HEIGHT / v + HOLD_S
    n = int(np.ceil(t_end / TIMESTEP / RECORD_EVERY - 1e-9)) * RECORD_EVERY
    return min(N_STEPS, n)


def score(ring: np.ndarray, ring0_z: float) -> float:
    """The pancake score from ring sphere centres ``(12, 3)`` (m) and their initial mean height."""
    c = ring.mean(0)
    _, _, vt = np.linalg.svd(ring - c)
    n = vt[2] * np.sign(vt[2][2] if vt[2][2] != 0 else 1.0)
    tilt = float(np.arccos(np.clip(abs(n[2]), 0.0, 1.0)))
    near = int(np.sum(np.abs((ring - c) @ n) <= NEAR_PLANE))
    s_angle = 1.0 + tilt / (np.pi / 2)
    s_n = 2.0 - near / len(ring)
    penalty = max(1.0, abs(c[2] - (ring0_z + LIFT_HEIGHT)) / 0.04)
    return max(0.0, 4.0 - s_n * s_angle * penalty)


def measure(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> Measurement:
    """Score of the pancake on the last record (see the module docstring)."""
    if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)) and np.all(np.isfinite(sensordata))):
        return Measurement(float("nan"), True, "nan")
    pos = sensordata[:, : 3 * (PANCAKE_N_RING + 1)].reshape(len(sensordata), PANCAKE_N_RING + 1, 3)
    d = pos - pos[:1]
    moved = np.linalg.norm(d, axis=2).max()
    d[..., 2] = np.maximum(d[..., 2], 0.0)  # a fall is not a blow-up
    if np.linalg.norm(d, axis=2).max() > BLOWUP_DIST:
        return Measurement(float("nan"), True, "blow-up")
    if moved < MIN_MOTION:
        return Measurement(float("nan"), True, "no contact")
    ring = pos[-1, 1:]
    return Measurement(score(ring, float(pos[0, 1:, 2].mean())), False, "")
