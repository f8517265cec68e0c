"""scooping_grains: sweep the tool through loose grains in a box (TASKS.md, scooping_grains).

Scene (world frame, metres; box floor at ``z = 0``, box centred on ``x = y = 0``):

- An open box, inner ``BOX_INNER`` (0.23 m square), walls ``BOX_WALL_HEIGHT`` high, and
  ``N_GRAINS`` loose spheres (radius ``GRAIN_RADIUS`` 14.5 mm, ``GRAIN_MASS``, free
  joints, a little linear drag ``GRAIN_DAMPING``). Grains start at rest in a packing
  computed once per process (:func:`settled_grains`: a jittered lattice with the fixed
  ``GRAIN_SEED``, settled for ``SETTLE_STEPS`` in the box alone), so every run and tool
  meets the same pile. The drag (time constant ``GRAIN_MASS / GRAIN_DAMPING`` = 0.5 s,
  under 7% of a grain's weight at 0.3 m/s) is what lets the frictionless pile come to
  rest and a spilled grain stop: without it (scene version 2) 69 of the 100 grains still
  moved faster than 1 cm/s when a run began, and a grain flicked out of the box slid on
  the frictionless ground until it passed ``BLOWUP_DISTANCE``, which failed 6 of 59
  reference p-tools as "blow-ups". At rest, MuJoCo's sleeping (``SLEEP_TOLERANCE``) stops
  simulating the pile while the tool is away from it; MJX ignores the flag and simulates
  every grain.
- Contacts only grain<->grain, grain<->box, grain<->tool (contype/conaffinity bits):
  the tool passes through the box, which keeps the scene cheap and the placement
  simple. Solver: ``SOLVER`` x ``SOLVER_ITERATIONS`` (measured on the 2-core CPU, see
  the report in the tests).
- Tool: on the elbow, a revolute joint about world y (rotor inertia ``ELBOW_ARMATURE``,
  which keeps the contacts of the lightest tools stable at ``TIMESTEP``). The task frame (action axis up,
  grasp->action along +x) is used as is: the grasp centre is ``ELBOW_ARM`` (0.1 m) in +x
  of the elbow, the tool horizontal, the action part's opening up. The elbow sits at
  ``x = ELBOW_X`` and at the height that puts the action centre ``ACTION_DEPTH`` above
  the box floor after the 90 degree swing, so every tool's head goes through the pile.
  A ground plane around the box catches spilled grains.

Motion (open loop): a position servo (``SERVO_KP``, ``SERVO_KV``, torque limit
``SERVO_TORQUE``) follows a fixed ramp: down (+y rotation, which swings +x to -z) at
``SWING_RATE`` (1 rad/s) through 90 degrees, hold ``HOLD_BOTTOM`` (0.1 s), back up at
1 rad/s to 0, then hold for the rest of the run (0.56 s) so loose grains settle or fall off. On the way down
the head goes in back first; on the way up it moves opening first and scoops.

Measurement: the number of grains *held in the action part's cavity* at the end: grains
whose centre is at least ``ABOVE_BOTTOM`` (15 mm) above the bottom of the action part (a
site at its lowest point, read through a ``framepos`` sensor), at most ``RIM_MARGIN`` (a
grain radius: at least half the grain inside) above its rim (a ``rim`` site at the top of a
superparaboloid head; a convex superellipsoid part has no cavity, so its rim site sits at
its bottom and nothing counts), and within the action part's horizontal reach of its axis
(the distance of the ``catch`` site from the bottom one). Counting every grain above the
bottom, as the original did, scored grains resting on the flat top of a bottle or a hammer's
head as scooped: on ToolWeb's reference p-tools the best count per tool then ranked the
tools against the human labels at Spearman -0.08 (bottles 62 grains, bowls 22;
``benchmarks/sims_calibration.py``, scene version 1). Fails on NaN / an auto-reset (the
clock sensor goes back), a blow-up (a grain beyond ``BLOWUP_DISTANCE`` of the box or faster
than ``BLOWUP_SPEED``), or no grain moved by ``CONTACT_DEPTH`` ("no contact").
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from .._geometry import attach_tool, geom_aabb
from .._types import Measurement, ToolGeometry
from ._common import checked_perturbation, clock_went_back, enable_sleep, new_spec, quat_mat, rotvec_quat

__all__ = [
    "NAME",
    "N_TOOL_GEOMS",
    "TIMESTEP",
    "N_STEPS",
    "RECORD_EVERY",
    "THRESHOLDS",
    "N_GRAINS",
    "settled_grains",
    "build_spec",
    "controls",
    "elbow_target",
    "measure",
]

# ----------------------------------------------------------------------------- constants
NAME = "scooping_grains"
#: 24 slots: a single-part bowl is a shell of 12 staves (2 rings of 6), a ladle's head 6.
N_TOOL_GEOMS = 24
#: s. 2 ms until scene version 3; 5 ms with the elbow's armature, the grains' drag and
#: sleeping runs a rollout 2.9x faster (single thread, 10 reference p-tools, interleaved)
#: with nominal outputs correlated 0.997 with the 2 ms scene's (59 reference p-tools).
TIMESTEP = 0.005
N_STEPS = 760  # 3.8 s
RECORD_EVERY = 20
#: Provisional category thresholds in grains (the original's: 1 / 3 / 5).
THRESHOLDS = (1.0, 3.0, 5.0)

GRAVITY = -9.8  # m/s^2
BOX_INNER = 0.23  # m, square
BOX_WALL_HEIGHT = 0.10  # m
BOX_WALL_THICKNESS = 0.01  # m
BOX_FRICTION = 1.0  # (original 2000; MuJoCo takes the pair's max, so grains would stick)
N_GRAINS = 100
GRAIN_RADIUS = 0.0145  # m
GRAIN_MASS = 1e-4  # kg
GRAIN_FRICTION = 0.1
#: N s/m (and N m s/rad: a free joint's damping acts on all six dofs; frictionless
#: contacts exert no torque on a sphere, so the rotational part changes nothing).
GRAIN_DAMPING = 2e-4
#: m/s: MuJoCo C puts a tree to sleep once its speed stays below this.
SLEEP_TOLERANCE = 1e-3
GRAIN_SEED = 20250612
GRAIN_LATTICE = (7, 7)  # grains per layer (x, y)
SETTLE_STEPS = 600  # steps of TIMESTEP (3 s) to settle the pile once
#: m/s: the settled pile's fastest grain must be slower than this.
SETTLED_SPEED = 0.01
TOOL_FRICTION = 0.5
#: Every contact is frictionless (condim 1). With the original's grain friction 0.1
#: (condim 3) CG x 10, CG x 30 and Newton x 3-10 all let the settled pile of 0.1 g grains
#: sink through the floor and explode within 0.1 s; only PGS converged, and MJX has no
#: PGS. Frictionless grains still rest in a concave head and slide off a flat blade.
CONDIM = 1
SOLVER = mujoco.mjtSolver.mjSOL_CG
SOLVER_ITERATIONS = 10
ELBOW_ARM = 0.10  # m, elbow -> grasp centre along +x
ELBOW_X = -0.09  # m
#: kg m^2: rotor inertia of the elbow joint: a held tool moves with the arm, not like a
#: free body of its own mass. Without it, at the 5 ms step, the contacts of a 1 g tool with
#: the grains blew up (4 of 59 reference p-tools failed, all of 1-5 g).
ELBOW_ARMATURE = 0.01
#: m: the action centre's height above the floor at the bottom of the swing (the pile
#: is two layers, ~45 mm, deep); the tool may dip below the floor (it does not collide
#: with the box).
ACTION_DEPTH = 0.025
SWING_RATE = 1.0  # rad/s
SWING_ANGLE = np.pi / 2  # rad
HOLD_BOTTOM = 0.1  # s
SERVO_KP = 300.0  # N m/rad
SERVO_KV = 10.0  # N m s/rad (explicit, not a damping ratio: the same for every tool)
SERVO_TORQUE = 50.0  # N m
ABOVE_BOTTOM = 0.015  # m
RIM_MARGIN = GRAIN_RADIUS  # m: a held grain's centre is at most this far above the rim
#: Bumped when the scene or the measurement changes (labels of another version are not resumed).
SCENE_VERSION = 3
CONTACT_DEPTH = 0.005  # m
BLOWUP_DISTANCE = 2.0  # m
BLOWUP_SPEED = 20.0  # m/s

_GRAIN_BIT, _BOX_BIT, _TOOL_BIT = 1, 2, 4
_ELBOW = "elbow"
_TOOL_BODY = "tool"


def _add_options(spec: mujoco.MjSpec) -> None:
    opt = spec.option
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.solver = SOLVER
    opt.iterations = SOLVER_ITERATIONS
    opt.ls_iterations = 6
    opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    enable_sleep(spec, SLEEP_TOLERANCE)


def _add_box(spec: mujoco.MjSpec) -> None:
    """Floor and four walls; they collide with grains only."""
    h, t, w = BOX_WALL_HEIGHT, BOX_WALL_THICKNESS, BOX_INNER / 2
    kw = dict(contype=_BOX_BIT, conaffinity=_GRAIN_BIT, condim=CONDIM, friction=[BOX_FRICTION, 0.005, 0.0001],
              rgba=[0.6, 0.4, 0.3, 0.4])
    wb = spec.worldbody
    wb.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2.0, 2.0, 0.1], pos=[0, 0, -t], **kw)
    wb.add_geom(name="box_floor", type=mujoco.mjtGeom.mjGEOM_BOX, size=[w + t, w + t, t / 2], pos=[0, 0, -t / 2], **kw)
    for name, pos, size in (("box_xn", [-w - t / 2, 0, h / 2], [t / 2, w + t, h / 2]),
                            ("box_xp", [w + t / 2, 0, h / 2], [t / 2, w + t, h / 2]),
                            ("box_yn", [0, -w - t / 2, h / 2], [w, t / 2, h / 2]),
                            ("box_yp", [0, w + t / 2, h / 2], [w, t / 2, h / 2])):
        wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=size, pos=pos, **kw)


def _add_grains(spec: mujoco.MjSpec, positions: np.ndarray) -> None:
    for k, p in enumerate(positions):
        b = spec.worldbody.add_body(name=f"grain_{k}", pos=list(p))
        b.add_freejoint(name=f"grain_{k}").damping = [GRAIN_DAMPING, 0.0, 0.0]
        b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[GRAIN_RADIUS, 0, 0], mass=GRAIN_MASS,
                   contype=_GRAIN_BIT, conaffinity=_GRAIN_BIT | _BOX_BIT | _TOOL_BIT, condim=CONDIM,
                   friction=[GRAIN_FRICTION, 0.005, 0.0001], rgba=[0.9, 0.9, 0.3, 1])


def _lattice() -> np.ndarray:
    """``(N_GRAINS, 3)`` jittered lattice start of the settling run (fixed seed).

    Even layers ``nx x ny`` grains, odd layers ``(nx-1) x (ny-1)`` in the hollows; the
    jitter is small enough that no two grains overlap."""
    nx, ny = GRAIN_LATTICE
    pitch = BOX_INNER / max(nx, ny)
    rng = np.random.default_rng(GRAIN_SEED)
    pts: list[list[float]] = []
    layer = 0
    while len(pts) < N_GRAINS:
        odd = layer % 2
        for i in range(nx - odd):
            for j in range(ny - odd):
                if len(pts) < N_GRAINS:
                    pts.append([-BOX_INNER / 2 + (i + 0.5 + 0.5 * odd) * pitch,
                                -BOX_INNER / 2 + (j + 0.5 + 0.5 * odd) * pitch,
                                GRAIN_RADIUS * 1.05 + layer * 2.1 * GRAIN_RADIUS])
        layer += 1
    out = np.array(pts)
    gap = pitch - 2 * GRAIN_RADIUS
    out[:, :2] += rng.uniform(-0.45, 0.45, size=(N_GRAINS, 2)) * gap
    return out


@lru_cache(maxsize=1)
def settled_grains() -> np.ndarray:
    """``(N_GRAINS, 3)`` m: grain centres of the settled pile (computed once per process)."""
    spec = new_spec(f"{NAME}_settle", TIMESTEP, GRAVITY)
    _add_options(spec)
    _add_box(spec)
    _add_grains(spec, _lattice())
    m = spec.compile()
    d = mujoco.MjData(m)
    for _ in range(SETTLE_STEPS):
        mujoco.mj_step(m, d)
    pos = d.qpos.reshape(N_GRAINS, 7)[:, :3].copy()
    speed = np.linalg.norm(d.qvel.reshape(N_GRAINS, 6)[:, :3], axis=1).max()
    if not np.isfinite(pos).all() or np.abs(pos[:, :2]).max() > BOX_INNER / 2 or not speed < SETTLED_SPEED:
        raise RuntimeError(f"the grain pile did not settle inside the box (fastest grain {speed:.3g} m/s); "
                           "check the grain constants")
    pos.flags.writeable = False
    return pos


def _action_bottom(tool: ToolGeometry) -> tuple[np.ndarray, float, float]:
    """Lowest point of the action part (task frame, below its centre), its horizontal reach
    (m) and the height of its cavity's rim (m, task frame; the bottom's height for a convex
    superellipsoid part, which holds nothing)."""
    sel = np.asarray(tool.active, bool) & (np.asarray(tool.part) == 1)
    if not sel.any():
        sel = np.asarray(tool.active, bool)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for k in np.flatnonzero(sel):
        l_, h_ = geom_aabb(int(tool.geom_type[k]), np.asarray(tool.size[k], float), np.asarray(tool.pos[k], float),
                           quat_mat(tool.quat[k]))
        lo, hi = np.minimum(lo, l_), np.maximum(hi, h_)
    c = np.asarray(tool.action_centre, float)
    reach = float(max(np.abs(lo[:2] - c[:2]).max(), np.abs(hi[:2] - c[:2]).max()))
    rim = float(hi[2]) if tool.action_paraboloid else float(lo[2])
    return np.array([c[0], c[1], lo[2]]), reach, rim


def elbow_target(t: np.ndarray) -> np.ndarray:
    """Elbow angle target (rad, about +y; + swings the tool down) at times ``t`` (s)."""
    t = np.asarray(t, float)
    t1 = SWING_ANGLE / SWING_RATE
    t2 = t1 + HOLD_BOTTOM
    up = np.clip(SWING_ANGLE - SWING_RATE * (t - t2), 0.0, SWING_ANGLE)
    return np.where(t < t1, np.clip(SWING_RATE * t, 0.0, SWING_ANGLE), np.where(t < t2, SWING_ANGLE, up))


def build_spec(tool: ToolGeometry, perturbation: np.ndarray | None = None) -> mujoco.MjSpec:
    """The whole scene for one tool as an uncompiled ``mujoco.MjSpec``.

    Args:
      tool: ``N_TOOL_GEOMS`` primitives in the scooping_grains task frame.
      perturbation: ``(6,)`` tool pose offset ``(dx, dy, dz m, rx, ry, rz rad)`` relative
        to the elbow (rotation vector about the grasp centre), ``None`` = zeros.
    """
    p = checked_perturbation(NAME, N_TOOL_GEOMS, tool, perturbation)
    spec = new_spec(NAME, TIMESTEP, GRAVITY)
    _add_options(spec)
    _add_box(spec)
    _add_grains(spec, settled_grains())

    reach_x = ELBOW_ARM + float(tool.action_centre[0])
    elbow = spec.worldbody.add_body(name=_ELBOW, pos=[ELBOW_X, 0.0, ACTION_DEPTH + reach_x])
    elbow.add_joint(name=_ELBOW, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 1.0, 0.0], armature=ELBOW_ARMATURE)
    elbow.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0], mass=0.05, contype=0, conaffinity=0,
                   rgba=[0.3, 0.3, 0.3, 1])
    body = attach_tool(elbow, tool, name=_TOOL_BODY, pos=[ELBOW_ARM + p[0], p[1], p[2]], quat=rotvec_quat(p[3:]),
                       contype=_TOOL_BIT, conaffinity=0, friction=(TOOL_FRICTION, 0.005, 0.0001),
                       condim=CONDIM)
    bottom, reach, rim = _action_bottom(tool)
    body.add_site(name="action_bottom", pos=list(bottom), size=[0.005, 0, 0])
    body.add_site(name="rim", pos=[bottom[0], bottom[1], rim], size=[0.005, 0, 0], rgba=[0, 0, 0, 0])
    # the catch radius is the distance of this site from the bottom one: a site's size is
    # static in MJX, so a per-tool size would keep tools from sharing one batched model
    body.add_site(name="catch", pos=[bottom[0] + reach, bottom[1], bottom[2]], size=[0.005, 0, 0],
                  rgba=[0, 0, 0, 0])
    for site in ("action_bottom", "rim", "catch"):
        spec.add_sensor(name=site, type=mujoco.mjtSensor.mjSENS_FRAMEPOS, objtype=mujoco.mjtObj.mjOBJ_SITE,
                        objname=site)
    spec.add_sensor(name="clock", type=mujoco.mjtSensor.mjSENS_CLOCK)

    act = spec.add_actuator(name="elbow", target=_ELBOW, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=SERVO_KP, kv=SERVO_KV)
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-SERVO_TORQUE, SERVO_TORQUE]
    return spec


def controls(model: mujoco.MjModel) -> np.ndarray:
    """``(N_STEPS, 1)`` elbow angle targets (rad)."""
    if model.nu != 1:
        raise ValueError(f"{NAME} model must have 1 actuator (elbow), got nu={model.nu}")
    return elbow_target((np.arange(N_STEPS) + 1) * TIMESTEP)[:, None]


def measure(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> Measurement:
    """Grains held at the end, from ``qpos (T, nq)``, ``qvel (T, nv)``, ``sensordata (T, nsensordata)``."""
    qpos, qvel, sensordata = (np.asarray(a, float) for a in (qpos, qvel, sensordata))
    if not (np.isfinite(qpos).all() and np.isfinite(qvel).all() and np.isfinite(sensordata).all()):
        return Measurement(float("nan"), True, "nan")
    if clock_went_back(model, sensordata):
        return Measurement(float("nan"), True, "nan")
    qa = np.array([model.joint(f"grain_{k}").qposadr[0] for k in range(N_GRAINS)])
    va = np.array([model.joint(f"grain_{k}").dofadr[0] for k in range(N_GRAINS)])
    centres = qpos[:, qa[:, None] + np.arange(3)]  # (T, N, 3)
    speeds = np.linalg.norm(qvel[:, va[:, None] + np.arange(3)], axis=2)
    if np.abs(centres).max() > BLOWUP_DISTANCE or speeds.max() > BLOWUP_SPEED:
        return Measurement(float("nan"), True, "blow-up")
    if np.linalg.norm(centres - centres[0], axis=2).max() < CONTACT_DEPTH:
        return Measurement(float("nan"), True, "no contact")
    sa, sr, sc = (model.sensor(n).adr[0] for n in ("action_bottom", "rim", "catch"))
    bottom, rim = sensordata[-1, sa:sa + 3], sensordata[-1, sr:sr + 3]
    radius = float(np.linalg.norm(sensordata[-1, sc:sc + 3] - bottom))
    c = centres[-1]
    held = ((c[:, 2] >= bottom[2] + ABOVE_BOTTOM) & (c[:, 2] <= rim[2] + RIM_MARGIN)
            & (np.linalg.norm(c[:, :2] - bottom[:2], axis=1) <= radius))
    return Measurement(float(held.sum()), False, "")
