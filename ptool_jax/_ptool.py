"""P-tools: the paper's 25-number tool representation (METHOD.md 5 and 6).

A p-tool is two SQs, grasp and action, in the *canonical frame* (grasp centre at
the origin, grasp axes = frame axes), plus the tool's mass, plus the rigid
transform from the canonical frame back to the cloud it came from.

Vector layout (the authors' reference p-tools, 0-based)::

    0-8   grasp  a1 a2 a3 e1 e2 Kx Ky k t     (k bending radius m, 0 = none;
    9-17  action a1 a2 a3 e1 e2 Kx Ky k t      t = -1 superparaboloid, 0 superellipsoid)
    18-20 ga_vec: grasp centre -> action centre (m, canonical frame)
    21-23 a_orient: action ZYZ Euler angles (rad, canonical frame)
    24    mass (kg)

Task functions take 31 numbers: these 25, the centre of mass (3, m) and the
inertia diagonal (3, kg m^2) about it, both in the canonical frame.
"""

from __future__ import annotations

import dataclasses
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._mass import MassProperties, tool_mass_properties
from ._rotation import matrix_to_euler_zyz, rot_x, rot_y, rot_z
from ._sampling import sample_surface
from ._superquadric import SUPERPARABOLOID, Superquadric

__all__ = [
    "PTOOL_SIZE",
    "FEATURE_SIZE",
    "N_ORIENTATIONS",
    "PTool",
    "alternative_orientations",
    "ExtractedPTools",
    "extract_ptools",
    "load_reference_ptools",
]

PTOOL_SIZE = 25
FEATURE_SIZE = 31
#: Action orientations per (grasp, action) pair: the fit itself, +-pi/2 about the
#: action's x and y axes, and pi/2 about z (-pi/2 about z gives the same surface).
N_ORIENTATIONS = 6
#: An alternative orientation is kept if its fit score is at most this factor of the original's.
ORIENTATION_TOLERANCE = 1.05


def _part_vector(sq: Superquadric) -> jax.Array:
    return jnp.concatenate([sq.scale, sq.shape, sq.taper, sq.bend[None], -sq.kind[None].astype(sq.scale.dtype)])


def _part_from_vector(v: jax.Array, centre: jax.Array, euler: jax.Array) -> Superquadric:
    kind = jnp.where(v[8] < -0.5, SUPERPARABOLOID, 0).astype(jnp.int32)
    return Superquadric(scale=v[0:3], shape=v[3:5], euler_zyz=euler, centre=centre, taper=v[5:7], bend=v[7],
                        kind=kind)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PTool:
    """A tool as two SQs in the canonical frame, its mass and its pose in the cloud.

    Attributes (one p-tool; batches add leading axes):
      grasp: :class:`Superquadric`, centre 0 and Euler angles 0 (canonical frame).
      action: :class:`Superquadric` at ``ga_vec`` with ZYZ angles ``a_orient``.
      mass: ``()`` kg.
      rotation: ``(3, 3)`` canonical -> cloud rotation (the grasp SQ's axes in the cloud).
      translation: ``(3,)`` m, the grasp centre in the cloud frame.
    A single-part tool (bowl, plate, chopstick) has ``ga_vec = 0`` (concentric
    parts): its mass properties count the SQ once.
    """

    grasp: Superquadric
    action: Superquadric
    mass: jax.Array
    rotation: jax.Array
    translation: jax.Array

    # ------------------------------------------------------------------ construction
    @staticmethod
    def from_superquadrics(grasp: Superquadric, action: Superquadric, mass) -> "PTool":
        """A p-tool from grasp and action SQs fitted in the cloud frame (jit/vmap friendly)."""
        R = grasp.rotation
        ga = R.T @ (action.centre - grasp.centre)
        a_orient = matrix_to_euler_zyz(R.T @ action.rotation)
        zero3 = jnp.zeros(3, grasp.scale.dtype)
        g = grasp.replace(euler_zyz=zero3, centre=zero3)
        a = action.replace(euler_zyz=a_orient, centre=ga)
        return PTool(g, a, jnp.asarray(mass, grasp.scale.dtype), R, grasp.centre)

    @staticmethod
    def from_vector(v, rotation=None, translation=None) -> "PTool":
        """A p-tool from its 25-number vector ``(25,)`` (the canonical frame = the cloud frame
        unless ``rotation`` ``(3, 3)`` / ``translation`` ``(3,)`` say otherwise). Batch with vmap."""
        v = jnp.asarray(v)
        if v.shape[-1] != PTOOL_SIZE:
            raise ValueError(f"a p-tool vector has {PTOOL_SIZE} numbers, got shape {v.shape}")
        zero3 = jnp.zeros(3, v.dtype)
        g = _part_from_vector(v[0:9], zero3, zero3)
        a = _part_from_vector(v[9:18], v[18:21], v[21:24])
        R = jnp.eye(3, dtype=v.dtype) if rotation is None else jnp.asarray(rotation, v.dtype)
        t = zero3 if translation is None else jnp.asarray(translation, v.dtype)
        return PTool(g, a, v[24], R, t)

    # ------------------------------------------------------------------ views
    @property
    def single_part(self) -> jax.Array:
        """``()`` bool: grasp and action are concentric (one SQ used both ways)."""
        return jnp.sum(self.action.centre**2) < 1e-18

    def to_vector(self) -> jax.Array:
        """The 25-number vector (layout in the module docstring)."""
        return jnp.concatenate(
            [_part_vector(self.grasp), _part_vector(self.action), self.action.centre, self.action.euler_zyz,
             self.mass[None]]
        )

    def mass_properties(self) -> MassProperties:
        """Mass, centre of mass and inertia of the tool in the canonical frame."""
        return tool_mass_properties(self.grasp, self.action, self.mass, single_part=self.single_part)

    def features(self) -> jax.Array:
        """``(31,)`` task-function input: the vector, COM (m) and inertia diagonal (kg m^2)."""
        mp = self.mass_properties()
        return jnp.concatenate([self.to_vector(), mp.com, jnp.diag(mp.inertia)])

    def in_cloud_frame(self) -> tuple[Superquadric, Superquadric]:
        """The grasp and action SQs placed back in the cloud frame."""
        R, t = self.rotation, self.translation

        def place(sq: Superquadric) -> Superquadric:
            return sq.replace(euler_zyz=matrix_to_euler_zyz(R @ sq.rotation), centre=R @ sq.centre + t)

        return place(self.grasp), place(self.action)

    def render(self, key: jax.Array, n: int = 1000, frame: str = "canonical") -> tuple[jax.Array, jax.Array]:
        """Render to a point cloud: ``(points (2n, 3) m, part (2n,) 0 grasp / 1 action)``.

        ``frame`` is ``"canonical"`` or ``"cloud"``. A single-part tool samples its SQ
        once per part (the two halves coincide).
        """
        if frame not in ("canonical", "cloud"):
            raise ValueError(f"frame must be 'canonical' or 'cloud', got {frame!r}")
        g, a = (self.grasp, self.action) if frame == "canonical" else self.in_cloud_frame()
        kg, ka = jax.random.split(key)
        pts = jnp.concatenate([sample_surface(g, kg, n).points, sample_surface(a, ka, n).points])
        part = jnp.concatenate([jnp.zeros(n, jnp.int32), jnp.ones(n, jnp.int32)])
        return pts, part


# ---------------------------------------------------------------------- alternative orientations


_SCALE_PERMS = np.array([[0, 1, 2], [0, 2, 1], [0, 2, 1], [2, 1, 0], [2, 1, 0], [1, 0, 2]])


def alternative_orientations(sq: Superquadric) -> Superquadric:
    """The :data:`N_ORIENTATIONS` re-orientations of an action SQ, batched ``(6, ...)``.

    Index 0 is ``sq`` itself; 1, 2 turn its local frame by +pi/2, -pi/2 about its x
    axis, 3, 4 about y, 5 by pi/2 about z. The centre stays; the scales are permuted
    so the SQ's extents stay roughly in place (exact for a box-like shape with
    e1 = e2), shape, tapering and bending are kept: whether the result still fits
    the data is judged by its fit score (:func:`extract_ptools`).
    """
    h = jnp.pi / 2
    dt = sq.scale.dtype
    turns = jnp.stack([jnp.eye(3, dtype=dt), rot_x(jnp.asarray(h, dt)), rot_x(jnp.asarray(-h, dt)),
                       rot_y(jnp.asarray(h, dt)), rot_y(jnp.asarray(-h, dt)), rot_z(jnp.asarray(h, dt))])
    R = sq.rotation

    def one(T, perm):
        return sq.replace(euler_zyz=matrix_to_euler_zyz(R @ T), scale=sq.scale[perm])

    return jax.vmap(one)(turns, jnp.asarray(_SCALE_PERMS))


# ---------------------------------------------------------------------- many p-tools at once


@jax.jit
def _ptool_arrays(grasp: Superquadric, action: Superquadric, mass: jax.Array):
    """Vectors ``(K, 25)``, features ``(K, 31)``, rotations ``(K, 3, 3)`` and translations
    ``(K, 3)`` of the p-tools of batched grasp / action SQs ``(K,)`` (cloud frame)."""
    p = jax.vmap(PTool.from_superquadrics, (0, 0, None))(grasp, action, mass)
    return jax.vmap(PTool.to_vector)(p), jax.vmap(PTool.features)(p), p.rotation, p.translation


#: Rows per call of :func:`_ptool_arrays` in :func:`ptool_arrays` for a tool's extracted p-tools
#: (tens): 0.7 ms a call (512 rows took 5 ms, 8192 rows 148 ms; compiling 2-3 s each).
PTOOL_CHUNK = 64


def ptool_arrays(grasp: Superquadric, action: Superquadric, mass: float, chunk: int = PTOOL_CHUNK):
    """:func:`_ptool_arrays` on ``K`` pairs in calls of ``chunk`` rows (the last one padded by
    repeating rows), gathered in NumPy: one compilation per ``chunk`` serves every ``K``.
    Eager, a ``vmap`` of :meth:`PTool.from_superquadrics` compiled 85-95 small programs for
    each new ``K`` (measured: 1.8-3.8 s per ToolWeb mesh in :func:`extract_ptools`, against
    0.15-0.41 s now).

    Returns NumPy ``(vectors (K, 25), features (K, 31), rotations (K, 3, 3), translations (K, 3))``."""
    grasp, action = jax.tree.map(np.asarray, (grasp, action))
    K = grasp.scale.shape[0]
    m = jnp.asarray(mass, jnp.float64)
    out = []
    for s in range(0, K, chunk):
        idx = np.arange(s, s + chunk) % K if K >= chunk else np.arange(chunk) % K
        res = _ptool_arrays(jax.tree.map(lambda v: v[idx], grasp), jax.tree.map(lambda v: v[idx], action), m)
        n = min(chunk, K - s)
        out.append([np.asarray(r)[:n] for r in res])
    return tuple(np.concatenate([o[i] for o in out]) for i in range(4))


_alternatives = jax.jit(alternative_orientations)


# ---------------------------------------------------------------------- extraction


class ExtractedPTools(NamedTuple):
    """P-tools of one segmented tool (METHOD.md 6)."""

    vectors: np.ndarray  # (K, 25) p-tool vectors
    grasp_segment: np.ndarray  # (K,) segment id used as grasp
    action_segment: np.ndarray  # (K,) segment id used as action
    orientation: np.ndarray  # (K,) index into alternative_orientations
    fit_score: np.ndarray  # (K,) m: grasp score + action (re-oriented) score
    segment_ids: np.ndarray  # (S,) the fitted segments
    segment_sqs: Superquadric  # (S,) their fits, cloud frame
    segment_scores: np.ndarray  # (S,) m
    rotations: np.ndarray  # (K, 3, 3) canonical -> cloud
    translations: np.ndarray  # (K, 3)


@jax.jit
def _orientation_scores(sq: Superquadric, points: jax.Array, mask: jax.Array, key: jax.Array) -> jax.Array:
    from ._fit import symmetric_distance

    alts = alternative_orientations(sq)
    keys = jax.random.split(key, N_ORIENTATIONS)
    n = points.shape[0]
    return jax.lax.map(lambda a: symmetric_distance(points, mask, sample_surface(a[0], a[1], n).points), (alts, keys))


def extract_ptools(
    path_or_segments,
    mass: float,
    key: int = 0,
    *,
    min_segment_points: int = 20,
    tolerance: float = ORIENTATION_TOLERANCE,
    progress: bool = False,
) -> ExtractedPTools:
    """All p-tools of a segmented training mesh (METHOD.md 6).

    Fits one SQ per segment, then for every ordered pair (grasp segment i, action
    segment j != i) and every alternative orientation of the action SQ whose fit
    score is within ``tolerance`` x its original score, one p-tool. A mesh with a
    single segment gives single-part p-tools (the SQ as grasp and as action).

    Args:
      path_or_segments: a mesh/cloud file with segment ids, or a list of
        ``(segment_id, points (N, 3))`` pairs.
      mass: the tool's mass (kg), > 0.
      key: seed for the fitter and the fit-score samples.
    """
    from ._fit import fit_superquadrics, prepare_clouds
    from ._io import load_segments

    if not (np.isfinite(mass) and mass > 0):
        raise ValueError(f"mass must be a positive number of kilograms, got {mass}")
    if isinstance(path_or_segments, (str, os.PathLike)):
        segs = [(sid, pts) for sid, pts, _ in load_segments(path_or_segments)]
    else:
        segs = [(int(s), np.asarray(p, np.float64)) for s, p in path_or_segments]
    segs = [(s, p) for s, p in segs if len(p) >= min_segment_points]
    if not segs:
        raise ValueError(f"no segment has at least {min_segment_points} points")
    ids = np.array([s for s, _ in segs])
    fits = fit_superquadrics([p for _, p in segs], key, progress=progress)
    # the SQs indexed in NumPy (jnp indexing compiles per segment count), one segment at a time
    # where a program takes one, so a new mesh builds no new program
    seg_sqs = jax.tree.map(np.asarray, fits.sq)
    sqs = [jax.tree.map(lambda v, i=i: v[i], seg_sqs) for i in range(len(segs))]
    # orientation scores against each segment's (downsampled) points
    P, M = prepare_clouds([p for _, p in segs], 1000, seed=key)
    alt_scores = np.stack([
        np.asarray(_orientation_scores(sq, P[i], M[i], jax.random.key(key + i))) for i, sq in enumerate(sqs)
    ])  # (S, 6); column 0 re-scores the fit itself with the same sample size
    keep = alt_scores <= tolerance * alt_scores[:, :1]
    keep[:, 0] = True
    scores = np.asarray(fits.fit_score)
    pairs = [(i, j) for i in range(len(segs)) for j in range(len(segs)) if i != j] or [(0, 0)]
    rows = []
    for i, j in pairs:
        for o in np.flatnonzero(keep[j]):
            rows.append((i, j, int(o)))
    gi = np.array([r[0] for r in rows])
    aj = np.array([r[1] for r in rows])
    oo = np.array([r[2] for r in rows])
    grasp = jax.tree.map(lambda v: v[gi], seg_sqs)
    alts = jax.tree.map(lambda *v: np.stack(v), *[jax.tree.map(np.asarray, _alternatives(sq)) for sq in sqs])  # (S, 6)
    action = jax.tree.map(lambda v: v[aj, oo], alts)
    vec, _, rotations, translations = ptool_arrays(grasp, action, float(mass))
    fit_score = scores[gi] * (gi != aj) + alt_scores[aj, oo] / alt_scores[aj, 0] * scores[aj]
    return ExtractedPTools(
        vectors=vec,
        grasp_segment=ids[gi],
        action_segment=ids[aj],
        orientation=oo,
        fit_score=fit_score,
        segment_ids=ids,
        segment_sqs=fits.sq,
        segment_scores=scores,
        rotations=rotations,
        translations=translations,
    )


def load_reference_ptools(path=None) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The authors' 1564 reference p-tools: ``(vectors (K, 25), tool names (116,), tool masses (116,))``.

    ``path`` defaults to ``<data>/toolweb/reference/extracted_ptools_22-Nov-2017.mat``.
    """
    import scipy.io

    from ._io import find_data_dir

    if path is None:
        d = find_data_dir()
        if d is None:
            raise FileNotFoundError("the shared data directory was not found (set PTOOL_DATA)")
        path = d / "toolweb" / "reference" / "extracted_ptools_22-Nov-2017.mat"
    m = scipy.io.loadmat(str(path))
    names = [str(np.ravel(n)[0]) for n in np.ravel(m["tool_names"])]
    return np.asarray(m["all_ptools"], np.float64), names, np.ravel(m["tool_masses"]).astype(np.float64)
