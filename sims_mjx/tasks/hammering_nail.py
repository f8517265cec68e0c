"""hammering_nail: swing the tool about an elbow onto a nail; output = how far the nail went in (m).

Scene (TASKS.md): a 12.5 x 12.5 x 20 mm, 0.1 kg nail on a vertical slide joint (viscous
damping and Coulomb friction standing in for the wooden block's grip), its top 70 mm
above the table; the tool on a 30 cm arm about a world-y elbow, upright at the start.
The elbow is placed so that after a 90 degree swing the centre of the action part's
striking face (its local +z end) lands on the nail top.

Open-loop control (what replaces the original's "2 N m until the first contact"): the
schedule is fixed per tool by :func:`controls`, which integrates the free 1-DOF swing of
the compiled model (its elbow inertia and gravity torque) and switches the 2 N m torque
off :data:`CUTOFF_MARGIN_RAD` before the nominal contact angle; the tool coasts the
last few degrees. The first contact is found afterwards on the recorded trajectory
(nail moving, or the elbow suddenly decelerating), and the output is the nail's depth
:data:`MEASURE_AFTER_S` later. No contact, NaN, blow-up, or a contact too late to be
measured within the run are failures.

Collisions: only tool <-> nail (contype/conaffinity bits 1 and 2).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .._geometry import attach_tool
from .._types import Measurement, ToolGeometry
from ._common import mat_quat, new_spec, rot_xyz, rot_y

__all__ = ["NAME", "N_TOOL_GEOMS", "TIMESTEP", "N_STEPS", "RECORD_EVERY", "THRESHOLDS", "build_spec",
           "controls", "measure"]

# ---------------------------------------------------------------------- scene constants
NAME = "hammering_nail"
N_TOOL_GEOMS = 16
TIMESTEP = 0.001  # s
N_STEPS = 1200  # 1.2 s: a swing of up to 0.7 s plus the 0.5 s measurement window
RECORD_EVERY = 4
#: Provisional category thresholds (m of nail travel), on this simulator's scale; calibrated later.
THRESHOLDS = (0.0005, 0.0015, 0.003)

GRAVITY = -9.8  # m/s^2
SOLVER_ITERATIONS = 30
TABLE_TOP = 0.775  # m
TABLE_X = 0.75  # m, table centre
ARM_LENGTH = 0.3  # m, elbow -> grasp centre
TORQUE = 2.0  # N m about +y
CUTOFF_MARGIN_RAD = np.deg2rad(3.0)  # torque off this much before the nominal contact angle
SWING_RAD = np.pi / 2
#: The arm's speed limit (rad/s): the torque is off while the free swing is faster. Without
#: it a 5 g chopstick under 2 N m reaches ~100 rad/s (30 m/s) and tunnels through the nail.
OMEGA_MAX = 12.0
NAIL_HALF = (0.00625, 0.00625, 0.010)  # m (a capsule of this radius and total half-height)
NAIL_MASS = 0.1  # kg
NAIL_TOP = 0.070  # m above the table
NAIL_DAMPING = 40.0  # N s/m
NAIL_FRICTION = 400.0  # N, Coulomb friction of the slide (original ~1200 N; ours calibrated to ODE's scale)
#: Near-hard Coulomb friction: a soft frictionloss acts like a damper and lets the nail creep.
NAIL_FRICTION_SOLREF = (0.002, 1.0)
NAIL_FRICTION_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
NAIL_TRAVEL = 0.045  # m, slide range
NAIL_CONTACT_FRICTION = 0.5
CONTACT_SOLREF = (0.002, 1.0)  # stiff impacts (timeconst = 2 dt)
TOOL_FRICTION = 0.5
MEASURE_AFTER_S = 0.5  # s after the first contact
ELBOW_ARMATURE = 1e-4  # kg m^2, keeps very light tools well conditioned
#: A run has blown up if any speed exceeds this (m/s or rad/s) or the nail leaves its slide.
BLOWUP_SPEED = 500.0
CONTACT_DECEL = 0.3
CONTACT_DEPTH = 5e-5  # m of nail travel that counts as a contact (below: creep under the nail's weight)  # relative drop of the elbow speed between records that counts as a hit
_TOOL_BITS, _NAIL_BITS = 1, 2

NAIL_TOP_WORLD = np.array([TABLE_X, 0.0, TABLE_TOP + NAIL_TOP])


def striking_point(tool: ToolGeometry) -> np.ndarray:
    """``(3,)`` task-frame centre of the action part's +z face (m, grasp centre = origin)."""
    return tool.action_centre + tool.action_axes[:, 2] * tool.action_scale[2]


def elbow_position(tool: ToolGeometry) -> np.ndarray:
    """World elbow position such that the striking point meets the nail top after the swing."""
    f = np.array([0.0, 0.0, ARM_LENGTH]) + striking_point(tool)
    return NAIL_TOP_WORLD - rot_y(SWING_RAD) @ f


def build_spec(tool: ToolGeometry, perturbation: np.ndarray) -> mujoco.MjSpec:
    """The scene for one tool; ``perturbation`` ``(6,)`` offsets the tool in the arm frame (m, rad)."""
    p = np.asarray(perturbation, float)
    spec = new_spec(NAME, TIMESTEP, GRAVITY)
    o = spec.option
    # enough solver iterations for the impact to converge (with 4, C's Newton stops early
    # and the hammer bounces off; converged C and MJX agree)
    o.iterations = SOLVER_ITERATIONS
    o.ls_iterations = 20
    o.integrator = mujoco.mjtIntegrator.mjINT_EULER
    wb = spec.worldbody
    # table and block: visual only (no collision pairs)
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.4565, 0.4565, 0.01],
                pos=[TABLE_X, 0, TABLE_TOP - 0.01], contype=0, conaffinity=0, rgba=[0.6, 0.5, 0.4, 1])
    wb.add_geom(name="block", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.01875],
                pos=[TABLE_X, 0, TABLE_TOP + 0.01875], contype=0, conaffinity=0, rgba=[0.7, 0.6, 0.3, 1])
    nail = wb.add_body(name="nail", pos=list(NAIL_TOP_WORLD - np.array([0, 0, NAIL_HALF[2]])))
    nail.add_joint(name="nail_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], damping=NAIL_DAMPING,
                   frictionloss=NAIL_FRICTION, limited=mujoco.mjtLimited.mjLIMITED_TRUE, range=[-NAIL_TRAVEL, 0.0], solref_friction=list(NAIL_FRICTION_SOLREF),
                   solimp_friction=list(NAIL_FRICTION_SOLIMP))
    # a round-headed nail (capsule): face-on-face box impacts are the least reproducible contact
    # (C and MJX pick different contact points); a capsule gives one well-defined contact
    r = NAIL_HALF[0]
    nail.add_geom(name="nail_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, NAIL_HALF[2] - r, 0],
                  mass=NAIL_MASS,
                  contype=_NAIL_BITS, conaffinity=_TOOL_BITS, friction=[NAIL_CONTACT_FRICTION, 0.005, 0.0001],
                  solref=list(CONTACT_SOLREF), rgba=[0.6, 0.6, 0.7, 1])
    elbow = wb.add_body(name="arm", pos=list(elbow_position(tool)))
    elbow.add_joint(name="elbow", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], armature=ELBOW_ARMATURE)
    # the arm itself is massless; the tool body carries the SQ mass properties
    R = rot_xyz(p[3:6])
    attach_tool(elbow, tool, name="tool", pos=np.array([0, 0, ARM_LENGTH]) + p[:3], quat=mat_quat(R),
                contype=_TOOL_BITS, conaffinity=_NAIL_BITS, friction=(TOOL_FRICTION, 0.005, 0.0001),
                solref=CONTACT_SOLREF)
    act = spec.add_actuator(name="elbow_torque", target="elbow", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_motor()
    return spec


def _swing(model: mujoco.MjModel, until: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Free swing under the full torque, without the nail: ``(theta (n+1,), omega (n+1,))``,
    integrated for ``n = N_STEPS`` steps or until ``theta`` first reaches ``until`` (rad).

    Same semi-implicit Euler as MuJoCo's, with the elbow inertia (tool + armature)
    and the gravity torque ``m g r_x(theta)`` of the compiled model.
    """
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    j = model.joint("elbow")
    dof = int(j.dofadr[0])
    e = np.zeros(model.nv)
    e[dof] = 1.0
    col = np.zeros(model.nv)
    mujoco.mj_mulM(model, d, col, e)
    inertia = float(col[dof])
    arm = model.body("arm").id
    r = d.subtree_com[arm] - d.xanchor[j.id]
    mg = float(model.body_subtreemass[arm]) * -GRAVITY
    r0, r2 = float(r[0]), float(r[2])
    th, om = [0.0], [0.0]
    for _ in range(N_STEPS):  # Python floats: several times faster than numpy scalars, the same numbers
        if th[-1] >= until:
            break
        rx = r0 * math.cos(th[-1]) + r2 * math.sin(th[-1])  # com x offset after rotating by theta about +y
        tau = TORQUE if om[-1] < OMEGA_MAX else 0.0
        om.append(om[-1] + TIMESTEP * ((tau + mg * rx) / inertia))
        th.append(th[-1] + TIMESTEP * om[-1])
    return np.array(th), np.array(om)


def controls(model: mujoco.MjModel) -> np.ndarray:
    """``(N_STEPS, 1)`` elbow torque (N m) from the free swing (:func:`_swing`).

    :data:`TORQUE` while the swing is slower than :data:`OMEGA_MAX`, until
    :data:`CUTOFF_MARGIN_RAD` before the nominal contact angle; 0 afterwards.
    """
    th, om = _swing(model, until=SWING_RAD - CUTOFF_MARGIN_RAD)
    cut = len(th) - 1  # the first step at the cutoff angle (N_STEPS if never reached)
    u = np.zeros(N_STEPS)
    u[:cut] = np.where(om[:cut] < OMEGA_MAX, TORQUE, 0.0)
    return u[:, None]


def measure(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> Measurement:
    """Nail travel (m) from the first tool-nail contact to :data:`MEASURE_AFTER_S` later."""
    qa, qn = int(model.joint("elbow").qposadr[0]), int(model.joint("nail_z").qposadr[0])
    va = int(model.joint("elbow").dofadr[0])
    if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
        return Measurement(float("nan"), True, "nan")
    if np.max(np.abs(qvel)) > BLOWUP_SPEED or np.min(qpos[:, qn]) < -NAIL_TRAVEL - 0.005:
        return Measurement(float("nan"), True, "blow-up")
    depth = -qpos[:, qn]
    om = qvel[:, va]
    moved = np.nonzero(depth - depth[0] > CONTACT_DEPTH)[0]
    # a hit: the elbow speed drops sharply between two records (nothing else slows a free swing)
    drop = (om[1:] < (1 - CONTACT_DECEL) * om[:-1]) & (om[:-1] > 0.2)
    hit = np.nonzero(drop)[0] + 1
    cands = [int(x[0]) for x in (moved, hit) if x.size]
    if not cands:
        return Measurement(float("nan"), True, "no contact")
    k0 = min(cands) - 1 if min(cands) > 0 else 0
    dt_rec = TIMESTEP * RECORD_EVERY
    k1 = k0 + int(round(MEASURE_AFTER_S / dt_rec))
    if k1 >= len(depth):
        return Measurement(float("nan"), True, "timeout")
    return Measurement(float(depth[k1] - depth[k0]), False, "")
