"""A p-tool as a fixed number of MuJoCo primitives in a task's frame (TASKS.md).

Slot layout (the same for every tool of a task, so MJX can batch different tools and
``mujoco.rollout`` sees one model signature): ``G = n_geoms`` slots, a multiple of 4.
Slots ``[0, G/2)`` belong to the grasp part, ``[G/2, G)`` to the action part; inside a
part, slot pairs ``(2i, 2i+1)`` are ``(CAPSULE, BOX)`` for segment ``i``. Each segment
uses exactly one of its pair:

- superellipsoid parts become a chain of ``G/4`` segments along their long axis,
  following bending and tapering (the segment frames follow the bent axis, the
  segment sizes are the bounds of the deformed surface over the segment): round
  sections -> capsules, flat or square-ish sections (blades, boxes) -> boxes;
- a superparaboloid part (a concave head: bowl, ladle) becomes a shell of thin box
  staves along its meridians (one or two rings), so grains can sit inside it;
- a single-part tool (``ga_vec = 0``: bowl, chopstick) spreads one chain of ``G/2``
  segments (or shell of ``G/2`` staves) over both blocks; all its slots have part 1.

The unused geom of a pair is padding (``active=False``): a tiny geom at the centre of
its active twin, buried inside it. Padding keeps the *same* contype/conaffinity as the
active geoms (MJX fixes the collision pairs from contype/conaffinity at trace time, so
they must not vary across a batch); it is too small and too deep inside the tool to
ever touch anything. Mass, centre of mass and inertia come from the SQ formulas
(``PTool.mass_properties``), not from the primitives (:func:`attach_tool` sets them
explicitly on the tool body).
"""

from __future__ import annotations

from functools import lru_cache

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import ptool_jax as pt

from ._types import ToolGeometry
from .tasks._common import rot_y, rot_z

__all__ = [
    "TASK_DIRECTIONS",
    "PADDING_SIZE",
    "task_rotation",
    "tool_geometry",
    "tool_geometries",
    "attach_tool",
]

#: task -> (action vector, centres direction), TASKS.md "Orientation for the task".
TASK_DIRECTIONS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "hammering_nail": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "lifting_pancake": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
    "rolling_dough": ((0.0, 1.0, 0.0), (2**-0.5, 0.0, -(2**-0.5))),
    "cutting_lasagna": ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
    "scooping_grains": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
}
#: Size (m) of padding geoms (sphere radius / capsule radius and half-length / box half-sides).
PADDING_SIZE = 1e-4
#: Default ``G`` when a task module does not define ``N_TOOL_GEOMS``.
DEFAULT_N_GEOMS = 16
#: A section whose thinner half-size is below this fraction of the wider is flat (-> box).
FLAT_RATIO = 0.5
#: Sections with ``e2`` below this are square-ish (-> box).
SQUARE_E2 = 0.6
#: Half-thickness (m) of the staves of a concave (superparaboloid) shell, at least.
SHELL_HALF_THICKNESS = 0.0015
_SECTIONS_PER_SEGMENT, _SECTION_POINTS = 9, 32  # canonical sections sampled per chain segment
_CAP, _BOX = int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_BOX)


# ---------------------------------------------------------------------- orientation


def _directions(task) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(task, str):
        if task not in TASK_DIRECTIONS:
            raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASK_DIRECTIONS)}")
        a, c = TASK_DIRECTIONS[task]
    else:
        a, c = task
    a = np.asarray(a, float)
    c = np.asarray(c, float)
    a = a / np.linalg.norm(a)
    c = c - (c @ a) * a
    if np.linalg.norm(c) < 1e-9:
        raise ValueError("the task's centres direction must not be parallel to its action vector")
    return a, c / np.linalg.norm(c)


def _unit_perp(v: np.ndarray, axis: np.ndarray) -> np.ndarray | None:
    w = v - (v @ axis) * axis
    n = np.linalg.norm(w)
    return None if n < 1e-9 * max(1.0, np.linalg.norm(v)) or n < 1e-12 else w / n


def _euler_zyz(angles: np.ndarray) -> np.ndarray:
    """NumPy twin of :func:`ptool_jax.euler_zyz_to_matrix` (``(3,)`` rad -> ``(3, 3)``) for host-side
    geometry: the same products in the same order (bitwise equal on all 1564 reference p-tools),
    without JAX's per-operation dispatch (21 us instead of 6 ms)."""
    return rot_z(angles[0]) @ rot_y(angles[1]) @ rot_z(angles[2])


def task_rotation(vector: np.ndarray, task) -> np.ndarray:
    """``(3, 3)`` rotation from the canonical frame to the task frame.

    The action part's local z axis goes to the task's action vector; then, about that
    axis, the grasp->action vector ``ga_vec`` (its component normal to the axis) goes to
    the task's centres direction. Degenerate cases (``ga_vec`` zero, as for single-part
    tools, or parallel to the action axis) fall back, in order, on the grasp part's
    z axis (the handle), its x axis, then the canonical x axis, whichever first has a
    component normal to the action axis: the result is deterministic.

    Args:
      vector: ``(25,)`` p-tool.
      task: a task name (``TASK_DIRECTIONS``) or a pair ``(action_vector, centres_direction)``.
    """
    v = np.asarray(vector, float)
    a, c = _directions(task)
    A = _euler_zyz(v[21:24])
    z = A[:, 2]
    d = None
    for cand in (v[18:21], np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        d = _unit_perp(cand, z)
        if d is not None:
            break
    S = np.stack([d, np.cross(z, d), z], axis=1)
    T = np.stack([c, np.cross(a, c), a], axis=1)
    return T @ S.T


# ---------------------------------------------------------------------- deformation (numpy)


def _spow(c: np.ndarray, e: float) -> np.ndarray:
    return np.sign(c) * np.abs(c) ** e


def _taper(p: np.ndarray, k: np.ndarray, a3: float) -> np.ndarray:
    f = p[..., 2:3] / a3
    return np.concatenate([p[..., 0:1] * (k[0] * f + 1), p[..., 1:2] * (k[1] * f + 1), p[..., 2:3]], -1)


def _bend(p: np.ndarray, kappa: float) -> np.ndarray:
    if kappa == 0.0:
        return p
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    th = kappa * z
    X = x * np.cos(th) + (1 - np.cos(th)) / kappa
    Z = np.sin(th) / kappa - x * np.sin(th)
    return np.stack([X, y, Z], -1)


class _Part:
    """One SQ's numbers, host side (``[a1 a2 a3 e1 e2 Kx Ky k t]``)."""

    def __init__(self, v9: np.ndarray):
        self.scale = np.asarray(v9[0:3], float)
        self.e1, self.e2 = float(v9[3]), float(v9[4])
        self.paraboloid = bool(v9[8] < -0.5)
        self.taper = np.zeros(2) if self.paraboloid else np.asarray(v9[5:7], float)
        k = float(v9[7])
        self.kappa = 0.0 if (k == 0.0 or self.paraboloid) else 1.0 / k


# ---------------------------------------------------------------------- primitives of one part


def _chain(part: _Part, n: int) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """``n`` segments ``(type, size (3,), pos (3,), R (3, 3))`` in the part's local frame.

    The chain runs along local z when z is the long axis (or the part is bent or
    tapered, which act along z), else along the longer of x and y. Each segment's frame
    follows the bent axis at the segment's middle; its size bounds the deformed surface
    over the segment (exact canonical sections, then taper and bend).
    """
    a1, a2, a3 = part.scale
    deformed = part.kappa != 0.0 or bool(np.any(part.taper != 0.0))
    if a3 >= 0.8 * max(a1, a2) or (deformed and a3 >= 0.5 * max(a1, a2)):
        ax = 2
    else:
        ax = 0 if a1 >= a2 else 1
    L = part.scale[ax]
    edges = np.linspace(-L, L, n + 1)
    segs = []
    for i in range(n):
        lo, hi = edges[i], edges[i + 1]
        pts = _section_points(part, ax, np.linspace(lo, hi, _SECTIONS_PER_SEGMENT))
        mid = 0.5 * (lo + hi)
        if ax == 2:
            th = part.kappa * mid
            c = _bend(np.array([0.0, 0.0, mid]), part.kappa)
            t = np.array([np.sin(th), 0.0, np.cos(th)])
            nx = np.array([np.cos(th), 0.0, -np.sin(th)])
            R = np.stack([nx, [0.0, 1.0, 0.0], t], 1)
        else:
            c = np.zeros(3)
            c[ax] = mid
            perm = (1, 2, 0) if ax == 0 else (2, 0, 1)  # geom x, y, z = local axes; geom z = chain axis
            R = np.eye(3)[:, list(perm)]
        loc = (pts - c) @ R  # coordinates in the segment frame
        lo3, hi3 = loc.min(0), loc.max(0)
        half = np.maximum(0.5 * (hi3 - lo3), PADDING_SIZE)
        centre = c + R @ (0.5 * (hi3 + lo3))
        hx, hy = half[0], half[1]
        flat = min(hx, hy) < FLAT_RATIO * max(hx, hy) or (ax == 2 and part.e2 < SQUARE_E2) or (
            ax != 2 and part.e1 < SQUARE_E2)
        if flat:
            segs.append((_BOX, half.copy(), centre, R))
            continue
        r = 0.5 * (hx + hy)
        s0, s1 = -half[2], half[2]
        cut = r if part.e1 >= 0.7 else 0.75 * r  # flat ends: balance cap gap vs overshoot
        if i == 0:
            s0 = s0 + cut
        if i == n - 1:
            s1 = s1 - cut
        if s0 > s1:
            s0 = s1 = 0.5 * (s0 + s1)
        hl = max(0.5 * (s1 - s0), PADDING_SIZE)
        centre = centre + R[:, 2] * 0.5 * (s0 + s1)
        segs.append((_CAP, np.array([r, hl, 0.0]), centre, R))
    return segs


def _section_points(part: _Part, ax: int, us: np.ndarray) -> np.ndarray:
    """Deformed local surface points on the canonical sections ``q[ax] = u`` for ``u`` in ``us``.

    Across z the section is the superellipse (exponent ``e2``) of radius
    ``rho = (1 - |z/a3|^(2/e1))^(e1/2)``; across x (or y) it is the curve
    ``|y/a2|^(2/e2) = (1 - |z/a3|^(2/e1))^(e1/e2) - |x/a1|^(2/e2)``, sampled in z.
    """
    a = part.scale
    e1, e2 = part.e1, part.e2
    k = _SECTION_POINTS
    out = []
    for u in us:
        f = min(abs(u) / a[ax], 1.0)
        if ax == 2:
            rho = (1.0 - f ** (2.0 / e1)) ** (e1 / 2.0)
            om = np.linspace(-np.pi, np.pi, k, endpoint=False)
            q = np.stack([a[0] * rho * _spow(np.cos(om), e2), a[1] * rho * _spow(np.sin(om), e2),
                          np.full(k, u)], -1)
        else:
            o = 1 - ax  # the other in-plane axis
            s = f ** (2.0 / e2)
            zmax = a[2] * max(1.0 - s ** (e2 / e1), 0.0) ** (e1 / 2.0)
            z = zmax * _spow(np.linspace(-1.0, 1.0, k // 2), 0.5)
            base = np.clip(1.0 - np.abs(z / a[2]) ** (2.0 / e1), 0.0, None) ** (e1 / e2) - s
            w = a[o] * np.clip(base, 0.0, None) ** (e2 / 2.0)
            q = np.zeros((2 * z.size, 3))
            q[:, ax] = u
            q[:, o] = np.concatenate([w, -w])
            q[:, 2] = np.concatenate([z, z])
        out.append(q)
    q = np.concatenate(out)
    return _bend(_taper(q, part.taper, a[2]), part.kappa)


def _shell(part: _Part, n: int) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """``n`` thin box staves on a superparaboloid (apex at 0, rim at z = a3), local frame."""
    a1, a2, a3 = part.scale
    levels = 2 if n >= 12 else 1
    m = n // levels
    th = max(SHELL_HALF_THICKNESS, 0.02 * min(a1, a2))

    def point(s: float, phi: float) -> np.ndarray:
        return np.array([a1 * s * _spow(np.cos(phi), part.e2), a2 * s * _spow(np.sin(phi), part.e2),
                         a3 * s ** (2.0 / part.e1)])

    segs = []
    for j in range(m):
        phi = 2 * np.pi * j / m
        for lev in range(levels):
            s0, s1 = lev / levels, (lev + 1) / levels
            p0, p1 = point(s0, phi), point(s1, phi)
            t = p1 - p0
            t = t / np.linalg.norm(t)
            dphi = 2 * np.pi / m
            w = point(s1, phi + 0.5 * dphi) - point(s1, phi - 0.5 * dphi)
            half_w = 0.5 * np.linalg.norm(w) * 1.1 + th
            w = w - (w @ t) * t
            w = w / np.linalg.norm(w)
            nrm = np.cross(w, t)
            R = np.stack([nrm, w, t], 1)
            half_l = 0.5 * np.linalg.norm(p1 - p0) + th
            segs.append((_BOX, np.array([th, half_w, half_l]), 0.5 * (p0 + p1), R))
    while len(segs) < n:  # leftover slots: duplicate the last stave (buried duplicate)
        segs.append(segs[-1])
    return segs


def _part_segments(part: _Part, n: int):
    return _shell(part, n) if part.paraboloid else _chain(part, n)


# ---------------------------------------------------------------------- mass properties (batched)


@lru_cache(maxsize=1)
def _mass_fn():
    def one(v):
        mp = pt.PTool.from_vector(v).mass_properties()
        return mp.mass, mp.com, mp.inertia, mp.volume

    return jax.jit(jax.vmap(one))


def _mass_properties(vectors: np.ndarray):
    """Mass, centre of mass, inertia and volume of ``(K, 25)`` p-tools, in one jit call whose
    batch is padded to a power of two (so a few compilations, ~3 s each, serve every ``K``)."""
    V = np.asarray(vectors, np.float64).reshape(-1, 25)
    k = len(V)
    pad = 1 << max(0, k - 1).bit_length()
    Vp = np.concatenate([V, np.repeat(V[-1:], pad - k, axis=0)]) if pad > k else V
    m, c, i, vol = _mass_fn()(jnp.asarray(Vp))
    return np.asarray(m)[:k], np.asarray(c)[:k], np.asarray(i)[:k], np.asarray(vol)[:k]


# ---------------------------------------------------------------------- the tool


def _n_geoms_for(task, n_geoms: int | None) -> int:
    if n_geoms is None:
        n_geoms = DEFAULT_N_GEOMS
        if isinstance(task, str):
            from .tasks import get_task

            try:
                n_geoms = int(getattr(get_task(task), "N_TOOL_GEOMS", DEFAULT_N_GEOMS))
            except ImportError:
                pass
    if n_geoms < 4 or n_geoms % 4:
        raise ValueError(f"n_geoms must be a positive multiple of 4 (capsule/box pairs per part), got {n_geoms}")
    return n_geoms


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(-1))
    return q


def geom_aabb(gtype: int, size: np.ndarray, pos: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (3,), hi (3,))``: the axis-aligned bounds of a box or capsule geom (MuJoCo
    ``size``) at ``pos`` with rotation ``R`` (a sphere is a capsule of half-length 0)."""
    if gtype == _BOX:
        ext = np.abs(R) @ size
    else:  # capsule along its local z
        ext = np.abs(R[:, 2]) * size[1] + size[0]
    return pos - ext, pos + ext


def tool_geometry(vector: np.ndarray, task, n_geoms: int | None = None, *, _mass=None) -> ToolGeometry:
    """A p-tool as ``G`` MuJoCo primitives in the task frame (layout in the module docstring).

    Args:
      vector: ``(25,)`` p-tool (m, rad, kg).
      task: task name (orientation from :data:`TASK_DIRECTIONS`, ``G`` from the task's
        ``N_TOOL_GEOMS``) or an ``(action_vector, centres_direction)`` pair.
      n_geoms: ``G``, a multiple of 4 (default: the task's ``N_TOOL_GEOMS``, else 16).

    Returns:
      :class:`ToolGeometry`; mass, com and inertia are the SQ formulas' rotated into the
      task frame.
    """
    v = np.asarray(vector, float)
    if v.shape != (25,):
        raise ValueError(f"a p-tool vector has shape (25,), got {v.shape}")
    G = _n_geoms_for(task, n_geoms)
    R = task_rotation(v, task)
    if _mass is None:
        m, com, inertia, _ = (x[0] for x in _mass_properties(v[None]))
    else:
        m, com, inertia = _mass
    grasp, action = _Part(v[0:9]), _Part(v[9:18])
    A = R @ _euler_zyz(v[21:24])
    ga = R @ v[18:21]
    single = float(np.sum(v[18:21] ** 2)) < 1e-18
    half = G // 2
    n_seg = G // 4
    # (part id, frame rotation, frame origin, segments) per block
    if single:
        segs = _part_segments(action, 2 * n_seg)
        blocks = [(1, A, ga, segs[:n_seg]), (1, A, ga, segs[n_seg:])]
    else:
        blocks = [(0, R, np.zeros(3), _part_segments(grasp, n_seg)), (1, A, ga, _part_segments(action, n_seg))]
    gtype = np.zeros(G, int)
    size = np.zeros((G, 3))
    pos = np.zeros((G, 3))
    quat = np.zeros((G, 4))
    active = np.zeros(G, bool)
    partid = np.zeros(G, int)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for b, (pid, Rf, of, segs) in enumerate(blocks):
        for i, (t, sz, p, Rs) in enumerate(segs):
            Rw = Rf @ Rs
            pw = Rf @ p + of
            q = _quat(Rw)
            for k, slot_type in enumerate((_CAP, _BOX)):
                s = b * half + 2 * i + k
                gtype[s] = slot_type
                pos[s], quat[s], partid[s] = pw, q, pid
                if slot_type == t:
                    active[s] = True
                    size[s] = sz
                    l_, h_ = geom_aabb(t, sz, pw, Rw)
                    lo, hi = np.minimum(lo, l_), np.maximum(hi, h_)
                else:
                    size[s] = (PADDING_SIZE, PADDING_SIZE, PADDING_SIZE if slot_type == _BOX else 0.0)
    return ToolGeometry(
        geom_type=gtype, size=size, pos=pos, quat=quat, active=active, part=partid,
        mass=float(m), com=R @ com, inertia=R @ inertia @ R.T,
        action_centre=ga, action_axes=A, action_scale=action.scale.copy(),
        grasp_axes=R.copy(), grasp_scale=grasp.scale.copy(), lower=lo, upper=hi,
        action_paraboloid=action.paraboloid,
    )


def tool_geometries(vectors: np.ndarray, task, n_geoms: int | None = None) -> list[ToolGeometry]:
    """:func:`tool_geometry` for ``(K, 25)`` p-tools, mass properties computed in one batch."""
    V = np.asarray(vectors, float).reshape(-1, 25)
    m, c, i, _ = _mass_properties(V)
    return [tool_geometry(V[k], task, n_geoms, _mass=(m[k], c[k], i[k])) for k in range(len(V))]


# ---------------------------------------------------------------------- into a scene


def attach_tool(parent: mujoco.MjsBody, tool: ToolGeometry, *, name: str = "tool", pos=(0.0, 0.0, 0.0),
                quat=(1.0, 0.0, 0.0, 0.0), contype: int = 1, conaffinity: int = 1, friction=(1.0, 0.005, 0.0001),
                solref=None, solimp=None, condim: int = 3, rgba=(0.8, 0.5, 0.2, 1.0)) -> mujoco.MjsBody:
    """Add the tool as a child body of ``parent`` with its ``G`` geoms and explicit inertia.

    The body frame is the task frame (grasp centre at the body origin) placed at
    ``pos``/``quat`` (wxyz) in ``parent``. Geoms have mass 0 and all the same
    contype/conaffinity (padding included, see the module docstring); the body's mass,
    centre of mass and full inertia are the SQ formulas' (``tool.mass`` etc.). Geom
    ``i`` is named ``f"{name}_g{i}"``.
    """
    body = parent.add_body(name=name, pos=list(pos), quat=list(quat))
    body.explicitinertial = True
    body.mass = max(float(tool.mass), 1e-6)
    body.ipos = np.asarray(tool.com, float)
    I = 0.5 * (tool.inertia + tool.inertia.T)
    floor = 1e-9
    body.fullinertia = [max(I[0, 0], floor), max(I[1, 1], floor), max(I[2, 2], floor), I[0, 1], I[0, 2], I[1, 2]]
    for i in range(len(tool.geom_type)):
        g = body.add_geom(name=f"{name}_g{i}", type=mujoco.mjtGeom(int(tool.geom_type[i])), size=tool.size[i],
                          pos=tool.pos[i], quat=tool.quat[i], contype=contype, conaffinity=conaffinity,
                          condim=condim, friction=list(friction), mass=0.0,
                          rgba=list(rgba) if tool.active[i] else [0, 0, 0, 0])
        if solref is not None:
            g.solref = list(solref)
        if solimp is not None:
            g.solimp = list(solimp)
    return body
