"""Loading and validating point clouds and meshes, and reading the label files.

Pure numpy (plus open3d / trimesh for normal estimation and non-PLY formats); no JAX.

PLY files (ASCII, binary little- and big-endian) are read by a small parser of our own so
that every vertex property (in particular the integer segment id ``segm`` of the ToolWeb
meshes) comes through exactly. Other formats (OBJ, OFF, STL, PCD, XYZ) go through
trimesh / open3d / numpy. Every loaded cloud is checked by :func:`validate_points`; all
problems are reported as :class:`CloudError` whose message names the file and the problem.

Lengths are metres throughout. Normals are unit vectors: taken from the file when it has
them (normalised; zero-length or non-finite ones are re-estimated), else computed from the
faces of a mesh (area weighted, sign from the winding, globally flipped if the signed volume
is negative), else estimated from the points with open3d (PCA over 30 neighbours). When a
file has both, its normals are checked against its faces: normals whose directions disagree
with the mesh are replaced by face normals, and mixed signs are made consistent with the
winding (several data files need this). Re-estimated normals take their sign from the nearest
known normals; in a cloud with no normal information at all each normal is pointed away from
the cloud's principal axis.
"""

from __future__ import annotations

import csv
import os
import re
import warnings
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import numpy as np

__all__ = [
    "PointCloud",
    "CloudError",
    "UnitsWarning",
    "SUPPORTED_EXTENSIONS",
    "load_cloud",
    "validate_points",
    "load_segments",
    "find_data_dir",
    "load_labels",
    "match_label_name",
]

SUPPORTED_EXTENSIONS: tuple[str, ...] = (".ply", ".obj", ".off", ".stl", ".pcd", ".xyz")

_MM_EXTENT_M = 5.0  # a cloud "in metres" larger than this is most likely in millimetres
_M_EXTENT_AS_MM = 5e-3  # a cloud "in millimetres" smaller than this (m) is most likely in metres
_DEGENERATE_RTOL = 1e-6  # singular-value ratio below which a cloud is planar / linear
_NORMAL_K = 30  # neighbours for open3d normal estimation
_ORIENT_K = 8  # neighbours with known normals used to orient a re-estimated one
_MAX_COLOUR_SEGMENTS = 16  # more distinct vertex colours than this = texture, not segments


class PointCloud(NamedTuple):
    """A loaded cloud. Lengths in metres."""

    points: np.ndarray  # (N, 3) float64, metres
    normals: np.ndarray  # (N, 3) float64 unit (zero rows only if estimate_normals=False)
    segments: np.ndarray | None  # (N,) int64 segment id per point, None when the file has none
    faces: np.ndarray | None  # (F, 3) int64 vertex indices, or None
    path: str | None  # the file it came from, None for in-memory data
    # True when the file had no normal information at all and every normal was estimated from
    # the points (pointed away from the main axis: wrong inside a concavity such as a bowl)
    normals_estimated: bool = False


class CloudError(ValueError):
    """A point cloud / mesh / label file that cannot be used; the message names file and problem."""


class UnitsWarning(UserWarning):
    """The cloud's size suggests it is not in the units it was loaded as."""


def _where(path: str | os.PathLike | None) -> str:
    return f"{os.fspath(path)}: " if path is not None else "point cloud: "


# --------------------------------------------------------------------------------------
# validation


def validate_points(
    points: Any, *, path: str | os.PathLike | None = None, min_points: int = 20
) -> np.ndarray:
    """Check a cloud and return it as a float64 (N, 3) array (metres, unchanged values).

    Raises :class:`CloudError` if it is not (N, 3), is empty, has fewer than ``min_points``
    points, has NaN/inf coordinates, or is degenerate (all points identical, collinear or
    planar: judged by the singular values of the centred points relative to the largest).
    """
    w = _where(path)
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise CloudError(f"{w}points are not a numeric array ({e})") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise CloudError(f"{w}points must be an (N, 3) array, got shape {arr.shape}")
    n = arr.shape[0]
    if n == 0:
        raise CloudError(f"{w}empty cloud: it has no points")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        nbad = int(bad.sum())
        first = int(np.flatnonzero(bad)[0])
        raise CloudError(
            f"{w}{nbad} of {n} points have NaN or infinite coordinates (first at row {first})"
        )
    if n < min_points:
        raise CloudError(
            f"{w}too few points: the cloud has {n} point{'s' if n != 1 else ''}, "
            f"a fit needs at least {min_points}"
        )
    centred = arr - arr.mean(axis=0)
    scale = float(np.abs(arr).max())
    s = np.linalg.svd(centred, compute_uv=False)
    if s[0] <= 1e-12 * max(scale, 1e-300) * np.sqrt(n) or s[0] == 0.0:
        raise CloudError(f"{w}degenerate cloud: all {n} points are identical")
    if s[1] < _DEGENERATE_RTOL * s[0]:
        raise CloudError(
            f"{w}degenerate cloud: the points are collinear (linear; they lie on one line)"
        )
    if s[2] < _DEGENERATE_RTOL * s[0]:
        raise CloudError(
            f"{w}degenerate cloud: the points are planar (they lie in one plane, no thickness)"
        )
    return arr


# --------------------------------------------------------------------------------------
# PLY

_PLY_TYPES: dict[str, str] = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


class _Prop(NamedTuple):
    name: str
    dtype: str  # numpy code without byte order, e.g. "f4"
    count_dtype: str | None  # list properties: dtype of the count, else None


class _Element(NamedTuple):
    name: str
    count: int
    props: list[_Prop]


def _parse_ply_header(data: bytes, path: str) -> tuple[str, list[_Element], int]:
    """Return (format, elements, byte offset of the body)."""
    bad = f"{path}: corrupt PLY header: "
    if not data.startswith(b"ply"):
        raise CloudError(bad + "the file does not start with 'ply'")
    m = re.search(rb"^end_header[ \t]*\r?\n", data[:1 << 20], re.MULTILINE)
    if m is None:
        m = re.search(rb"^end_header[ \t]*\r?$", data[:1 << 20], re.MULTILINE)  # empty body
        if m is None:
            raise CloudError(bad + "no 'end_header' line")
    try:
        text = data[: m.start()].decode("ascii")
    except UnicodeDecodeError:
        raise CloudError(bad + "non-ASCII bytes in the header") from None
    lines = text.splitlines()
    if lines[0].strip() != "ply":
        raise CloudError(bad + "the first line is not 'ply'")
    fmt: str | None = None
    elements: list[_Element] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        tok = raw.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        try:
            if tok[0] == "format":
                if len(tok) < 2 or tok[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                    raise ValueError(f"unknown format {' '.join(tok[1:])!r}")
                fmt = tok[1]
            elif tok[0] == "element":
                if len(tok) != 3:
                    raise ValueError("expected 'element <name> <count>'")
                count = int(tok[2])
                if count < 0:
                    raise ValueError(f"negative element count {count}")
                elements.append(_Element(tok[1], count, []))
            elif tok[0] == "property":
                if not elements:
                    raise ValueError("property before any element")
                if len(tok) == 5 and tok[1] == "list":
                    if tok[2] not in _PLY_TYPES or tok[3] not in _PLY_TYPES:
                        raise ValueError(f"unknown list type {tok[2]!r}/{tok[3]!r}")
                    prop = _Prop(tok[4], _PLY_TYPES[tok[3]], _PLY_TYPES[tok[2]])
                elif len(tok) == 3:
                    if tok[1] not in _PLY_TYPES:
                        raise ValueError(f"unknown property type {tok[1]!r}")
                    prop = _Prop(tok[2], _PLY_TYPES[tok[1]], None)
                else:
                    raise ValueError("malformed property line")
                elements[-1].props.append(prop)
            else:
                raise ValueError(f"unexpected keyword {tok[0]!r}")
        except ValueError as e:
            raise CloudError(bad + f"line {lineno} ({raw.strip()!r}): {e}") from None
    if fmt is None:
        raise CloudError(bad + "no 'format' line")
    vert = [e for e in elements if e.name == "vertex"]
    if not vert:
        raise CloudError(bad + "no 'element vertex' line")
    names = {p.name for p in vert[0].props}
    if not {"x", "y", "z"} <= names:
        raise CloudError(bad + f"vertex element lacks x/y/z properties (has {sorted(names)})")
    return fmt, elements, m.end()


def _read_binary_element(
    buf: memoryview, off: int, el: _Element, bo: str, path: str
) -> tuple[dict[str, Any], int]:
    """Read one binary element starting at byte ``off``; return (columns, new offset)."""
    n = el.count
    # Fast path: every list has the same length as in the first row -> one structured dtype.
    fields: list[tuple] = []
    counts: dict[int, int] = {}
    pos = off
    fixed = True
    for i, p in enumerate(el.props):
        if p.count_dtype is None:
            fields.append((f"p{i}", bo + p.dtype))
            pos += np.dtype(p.dtype).itemsize
        else:
            if n == 0:
                k = 0
            else:
                csize = np.dtype(p.count_dtype).itemsize
                if pos + csize > len(buf):
                    raise CloudError(f"{path}: file is truncated inside element '{el.name}'")
                k = int(np.frombuffer(buf, bo + p.count_dtype, 1, pos)[0])
            fields.append((f"c{i}", bo + p.count_dtype))
            fields.append((f"p{i}", bo + p.dtype, (k,)))
            counts[i] = k
            pos += np.dtype(p.count_dtype).itemsize + k * np.dtype(p.dtype).itemsize
    dt = np.dtype(fields)
    need = n * dt.itemsize
    if off + need <= len(buf):
        rec = np.frombuffer(buf, dt, n, off) if n else np.zeros(0, dt)
        for i, p in enumerate(el.props):
            if p.count_dtype is not None and n and not np.all(rec[f"c{i}"] == counts[i]):
                fixed = False
                break
        if fixed:
            cols = {p.name: rec[f"p{i}"] for i, p in enumerate(el.props)}
            return cols, off + need
    elif all(p.count_dtype is None for p in el.props):
        raise CloudError(
            f"{path}: file is truncated: element '{el.name}' needs {need} bytes "
            f"({n} rows), only {max(len(buf) - off, 0)} remain"
        )
    # Slow path: variable-length lists, row by row.
    cols_l: dict[str, list] = {p.name: [] for p in el.props}
    try:
        for _ in range(n):
            for p in el.props:
                if p.count_dtype is None:
                    cols_l[p.name].append(np.frombuffer(buf, bo + p.dtype, 1, off)[0])
                    off += np.dtype(p.dtype).itemsize
                else:
                    k = int(np.frombuffer(buf, bo + p.count_dtype, 1, off)[0])
                    off += np.dtype(p.count_dtype).itemsize
                    cols_l[p.name].append(np.frombuffer(buf, bo + p.dtype, k, off).copy())
                    off += k * np.dtype(p.dtype).itemsize
    except ValueError:
        raise CloudError(f"{path}: file is truncated inside element '{el.name}'") from None
    cols: dict[str, Any] = {}
    for p in el.props:
        cols[p.name] = np.asarray(cols_l[p.name]) if p.count_dtype is None else cols_l[p.name]
    return cols, off


def _read_ascii_element(lines: list[bytes], el: _Element, path: str) -> dict[str, Any]:
    """Parse the ``el.count`` text rows of one ASCII element."""
    n = el.count
    if len(lines) < n:
        raise CloudError(
            f"{path}: file is truncated: element '{el.name}' has {n} rows in the header "
            f"but only {len(lines)} data lines remain"
        )
    rows = lines[:n]
    cols: dict[str, Any] = {}
    has_list = any(p.count_dtype is not None for p in el.props)
    if n == 0:
        return {p.name: np.zeros((0,) if p.count_dtype is None else (0, 3)) for p in el.props}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table = np.loadtxt(rows, dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        table = None  # ragged rows or a non-numeric value
    if table is not None and table.shape[0] == n:
        width = table.shape[1]
        j = 0
        ok = True
        layout = []
        for p in el.props:
            if p.count_dtype is None:
                layout.append((p, j, None))
                j += 1
            else:
                if j >= width:
                    ok = False
                    break
                k = int(table[0, j])
                layout.append((p, j + 1, k))
                if not np.all(table[:, j] == k):
                    ok = False
                    break
                j += 1 + k
        if ok and j == width:
            for p, j, k in layout:
                cols[p.name] = table[:, j] if k is None else table[:, j : j + k]
            return cols
        if not has_list:
            raise CloudError(
                f"{path}: malformed '{el.name}' data: expected {len(el.props)} values per row, "
                f"found {width}"
            )
    elif not has_list:
        raise CloudError(
            f"{path}: malformed '{el.name}' data: every row needs {len(el.props)} numbers "
            f"(a row has a non-numeric value or the wrong number of values)"
        )
    # Slow path: variable-length lists.
    cols_l: dict[str, list] = {p.name: [] for p in el.props}
    for r, row in enumerate(rows):
        vals = row.split()
        j = 0
        try:
            for p in el.props:
                if p.count_dtype is None:
                    cols_l[p.name].append(float(vals[j]))
                    j += 1
                else:
                    k = int(float(vals[j]))
                    cols_l[p.name].append(np.array(vals[j + 1 : j + 1 + k], dtype=np.float64))
                    if len(cols_l[p.name][-1]) != k:
                        raise IndexError
                    j += 1 + k
        except (IndexError, ValueError):
            raise CloudError(f"{path}: malformed '{el.name}' data in row {r}") from None
    for p in el.props:
        cols[p.name] = np.asarray(cols_l[p.name]) if p.count_dtype is None else cols_l[p.name]
    return cols


def _triangulate(faces: Any, nv: int, path: str) -> np.ndarray | None:
    """Face lists (fixed (F, k) array or list of arrays) -> (F', 3) int64 by fan triangulation."""
    if faces is None or nv == 0:
        return None
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        f = faces.astype(np.int64)
        if f.shape[0] == 0:
            return None
        k = f.shape[1]
        if k < 3:
            raise CloudError(f"{path}: faces with fewer than 3 vertices")
        tris = np.concatenate([f[:, [0, i, i + 1]] for i in range(1, k - 1)], axis=0)
    else:
        out = []
        for poly in faces:
            poly = np.asarray(poly, dtype=np.int64)
            for i in range(1, len(poly) - 1):
                out.append((poly[0], poly[i], poly[i + 1]))
        if not out:
            return None
        tris = np.asarray(out, dtype=np.int64)
    if tris.size and (tris.min() < 0 or tris.max() >= nv):
        raise CloudError(
            f"{path}: a face refers to vertex {int(tris.max() if tris.max() >= nv else tris.min())} "
            f"but the file has {nv} vertices (indices 0..{nv - 1})"
        )
    return tris


_SEGMENT_NAMES = ("segm", "segment", "segment_id", "segmentation")
_NORMAL_NAMES = (("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z"))
_COLOUR_NAMES = (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


def _segments_from_colour(rgb: np.ndarray) -> np.ndarray | None:
    """Segment ids from a few flat vertex colours: red=0, green=1, blue=2, then the rest."""
    colours, inv = np.unique(rgb, axis=0, return_inverse=True)
    if len(colours) > _MAX_COLOUR_SEGMENTS:
        return None
    palette = [(255, 0, 0), (0, 255, 0), (0, 0, 255)]
    keyed = sorted(
        range(len(colours)),
        key=lambda i: (
            palette.index(tuple(colours[i])) if tuple(colours[i]) in palette else 3,
            tuple(colours[i]),
        ),
    )
    ids = np.empty(len(colours), dtype=np.int64)
    ids[keyed] = np.arange(len(colours))
    return ids[inv.ravel()]


def _load_ply(
    path: str, colour_segments: bool
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """Return (points, normals or None, segments or None, faces or None) from a PLY file."""
    data = Path(path).read_bytes()
    fmt, elements, body = _parse_ply_header(data, path)
    wanted = {"vertex", "face"}
    cols_by_el: dict[str, dict[str, Any]] = {}
    if fmt == "ascii":
        text = data[body:]
        lines = text.split(b"\n")
        while lines and not lines[-1].strip():
            lines.pop()
        if b"\n\n" in text.rstrip() or b"\r" in text or text[:1].isspace():
            lines = [ln for ln in lines if ln.strip()]
        i = 0
        for el in elements:
            cols_by_el[el.name] = _read_ascii_element(lines[i:], el, path)
            i += el.count
            if wanted <= cols_by_el.keys():
                break
    else:
        bo = "<" if fmt == "binary_little_endian" else ">"
        buf = memoryview(data)
        off = body
        for el in elements:
            cols_by_el[el.name], off = _read_binary_element(buf, off, el, bo, path)
            if wanted <= cols_by_el.keys():
                break
    v = cols_by_el["vertex"]
    points = np.stack([np.asarray(v[c], dtype=np.float64).reshape(-1) for c in ("x", "y", "z")], axis=1)
    normals = None
    for names in _NORMAL_NAMES:
        if all(c in v for c in names):
            normals = np.stack([np.asarray(v[c], dtype=np.float64).reshape(-1) for c in names], axis=1)
            break
    segments = None
    for name in _SEGMENT_NAMES:
        if name in v:
            s = np.asarray(v[name]).reshape(-1)
            if not np.all(np.isfinite(s)):
                raise CloudError(f"{path}: non-finite '{name}' segment ids")
            segments = s.astype(np.int64)
            break
    if segments is None and colour_segments:
        for names in _COLOUR_NAMES:
            if all(c in v for c in names) and len(points):
                rgb = np.stack([np.asarray(v[c]).reshape(-1) for c in names], axis=1)
                segments = _segments_from_colour(rgb)
                break
    faces = None
    if "face" in cols_by_el:
        fc = cols_by_el["face"]
        key = next((k for k in ("vertex_indices", "vertex_index") if k in fc), None)
        if key is not None:
            faces = _triangulate(fc[key], len(points), path)
    return points, normals, segments, faces


# --------------------------------------------------------------------------------------
# other formats


def _load_xyz(path: str) -> tuple[np.ndarray, np.ndarray | None]:
    text = Path(path).read_text(errors="replace").replace(",", " ")
    rows = [ln.split() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        return np.zeros((0, 3)), None
    width = len(rows[0])
    if width < 3 or any(len(r) != width for r in rows):
        raise CloudError(
            f"{path}: malformed .xyz: every line needs the same number (>= 3) of columns "
            f"'x y z [nx ny nz]'"
        )
    try:
        table = np.array(rows, dtype=np.float64)
    except ValueError:
        raise CloudError(f"{path}: malformed .xyz: non-numeric value") from None
    normals = table[:, 3:6] if width >= 6 else None
    return table[:, :3], normals


def _load_trimesh(path: str, ext: str) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    import trimesh

    try:
        obj = trimesh.load(path, process=False, file_type=ext.lstrip("."))
    except Exception as e:  # trimesh raises many kinds
        raise CloudError(f"{path}: cannot read {ext} file ({type(e).__name__}: {e})") from None
    if isinstance(obj, trimesh.Scene):
        geoms = list(obj.dump()) if obj.geometry else []
        meshes = [g for g in geoms if isinstance(g, trimesh.Trimesh)]
        if meshes:
            obj = trimesh.util.concatenate(meshes)
        elif geoms:
            obj = geoms[0]
        else:
            return np.zeros((0, 3)), None, None
    if isinstance(obj, trimesh.Trimesh):
        if ext == ".stl":
            obj.merge_vertices()
        pts = np.asarray(obj.vertices, dtype=np.float64)
        faces = np.asarray(obj.faces, dtype=np.int64)
        if len(faces) == 0:
            return pts, None, None
        return pts, np.asarray(obj.vertex_normals, dtype=np.float64), faces
    pts = np.asarray(getattr(obj, "vertices", np.zeros((0, 3))), dtype=np.float64)
    return pts.reshape(-1, 3) if pts.size else np.zeros((0, 3)), None, None


def _load_pcd(path: str) -> tuple[np.ndarray, np.ndarray | None]:
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pc = o3d.io.read_point_cloud(path, format="pcd")
    pts = np.asarray(pc.points, dtype=np.float64)
    normals = np.asarray(pc.normals, dtype=np.float64) if pc.has_normals() else None
    return pts, normals


# --------------------------------------------------------------------------------------
# normals


def _face_vertex_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals of a triangle mesh (not normalised; zero for loose vertices).

    The global sign is flipped if the mesh's signed volume about its centroid is negative
    (i.e. the faces are wound inwards).
    """
    c = points.mean(axis=0)
    a, b, d = points[faces[:, 0]] - c, points[faces[:, 1]] - c, points[faces[:, 2]] - c
    fn = np.cross(b - a, d - a)  # 2 * area * unit normal
    n = len(points)
    idx = faces.reshape(-1)
    w = np.repeat(fn, 3, axis=0)
    vn = np.stack([np.bincount(idx, weights=w[:, j], minlength=n) for j in range(3)], axis=1)
    if np.einsum("ij,ij->", a, fn) < 0:  # 6 * signed volume
        vn = -vn
    return vn


def _unit_rows(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v with each valid row scaled to unit length and invalid rows zeroed, valid mask)."""
    length = np.linalg.norm(v, axis=1)
    valid = np.isfinite(length) & (length > 1e-12)
    return np.where(valid[:, None], v / np.where(valid, length, 1.0)[:, None], 0.0), valid


def _orient_by_neighbours(
    points: np.ndarray, est: np.ndarray, ref_points: np.ndarray, ref_normals: np.ndarray
) -> np.ndarray:
    """Flip each row of ``est`` to agree with the summed normals of its nearest reference points."""
    from scipy.spatial import cKDTree

    kk = int(min(_ORIENT_K, len(ref_points)))
    _, nb = cKDTree(ref_points).query(points, k=kk)
    ref = ref_normals[np.asarray(nb).reshape(len(points), kk)].sum(axis=1)
    sign = np.where(np.einsum("ij,ij->i", est, ref) < 0, -1.0, 1.0)
    return est * sign[:, None]


def _pca_normals(points: np.ndarray) -> np.ndarray:
    """Unsigned unit normals by PCA over the ``_NORMAL_K`` nearest neighbours (open3d)."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    k = int(min(_NORMAL_K, max(len(points) - 1, 3)))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=k))
    return _unit_rows(np.asarray(pc.normals, dtype=np.float64))[0]


def _oriented_pca_normals(points: np.ndarray) -> np.ndarray:
    """PCA normals for a cloud with no normal information, each pointed away from the main axis.

    The sign of each normal is chosen so it points away from the cloud's principal axis (the
    line through the centroid along the largest PCA direction): right for handles, shafts and
    the two faces of a blade, wrong inside concavities (the bowl of a spoon). open3d's
    tangent-plane propagation was tried and is unreliable on thin tools (it connects the two
    sides of a blade).
    """
    est = _pca_normals(points)
    centred = points - points.mean(axis=0)
    step = max(1, len(points) // 20000)
    axis = np.linalg.svd(centred[::step], full_matrices=False)[2][0]
    radial = centred - np.outer(centred @ axis, axis)
    return est * np.where(np.einsum("ij,ij->i", est, radial) < 0, -1.0, 1.0)[:, None]


def _reconcile_with_faces(
    normals: np.ndarray, valid: np.ndarray, face_n: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Check file normals against the (consistently wound) mesh; return repaired (normals, valid).

    If they disagree in direction with the face normals (median |cos| < 0.9; some ToolWeb
    files carry such normals), the face normals replace them. If only their signs are mixed,
    the minority is flipped so that all follow the faces' winding, keeping the file's majority
    sign. Vertices with a face normal but no usable file normal take the face normal.
    """
    fu, fvalid = _unit_rows(face_n)
    both = valid & fvalid
    if not both.any():
        out = normals.copy()
        out[fvalid & ~valid] = fu[fvalid & ~valid]
        return out, valid | fvalid
    cos = np.einsum("ij,ij->i", normals[both], fu[both])
    if np.median(np.abs(cos)) < 0.9:
        out = np.where(fvalid[:, None], fu, normals)
        return out, valid | fvalid
    sgn = np.where(cos < 0, -1.0, 1.0)
    agree = float(sgn.mean())
    major = 1.0 if abs(agree) < 0.5 else float(np.sign(agree))  # no clear majority: the winding
    out = normals.copy()
    rows = np.flatnonzero(both)
    off = np.abs(cos) < 0.5  # this vertex's file normal is more than 60 degrees off the mesh
    out[rows] = np.where(off[:, None], major * fu[rows], normals[rows] * (sgn * major)[:, None])
    fill = fvalid & ~valid
    out[fill] = major * fu[fill]
    return out, valid | fvalid


def _finish_normals(
    points: np.ndarray, normals: np.ndarray | None, faces: np.ndarray | None, estimate: bool
) -> tuple[np.ndarray, bool]:
    """``(unit normals from the file / faces / points, whether all were estimated)``; see
    :func:`load_cloud`."""
    face_n = _face_vertex_normals(points, faces) if faces is not None and len(faces) else None
    if normals is not None:
        normals, valid = _unit_rows(np.asarray(normals, dtype=np.float64))
        if face_n is not None:
            normals, valid = _reconcile_with_faces(normals, valid, face_n)
    elif face_n is not None:
        normals, valid = _unit_rows(face_n)
    else:
        normals, valid = np.zeros_like(points), np.zeros(len(points), dtype=bool)
    if valid.all() or not estimate:
        return normals, False
    if not valid.any():
        return _oriented_pca_normals(points), True
    miss = ~valid
    est = _pca_normals(points)[miss]
    out = normals.copy()
    out[miss] = _orient_by_neighbours(points[miss], est, points[valid], normals[valid])
    return out, False


# --------------------------------------------------------------------------------------
# public loaders


def load_cloud(
    path: str | os.PathLike,
    *,
    units: str = "m",
    estimate_normals: bool = True,
    min_points: int = 20,
    colour_segments: bool = True,
) -> PointCloud:
    """Load a point cloud or mesh file as a :class:`PointCloud` in metres.

    Supported: ``.ply`` (ASCII / binary, with or without faces, with a per-vertex ``segm``
    int property), ``.obj``, ``.off``, ``.stl``, ``.pcd`` and ``.xyz`` (columns
    ``x y z [nx ny nz]``). ``units`` is the unit the file's coordinates are in, ``"m"`` or
    ``"mm"`` (multiplied by 1e-3). A ``UnitsWarning`` is emitted when a cloud loaded as
    metres is over 5 m across. With ``colour_segments`` a PLY without a segment property but
    with a few flat vertex colours (the colour-coded ToolWeb meshes) gets one segment per
    colour (red=0, green=1, blue=2, other colours after). Normals: see module docstring; with
    ``estimate_normals=False`` missing normals are left as zero rows. ``normals_estimated`` is
    True when the file had no normals and no faces, so that every normal was estimated.
    """
    p = os.fspath(path)
    if units not in ("m", "mm"):
        raise CloudError(f"{p}: units must be 'm' or 'mm', got {units!r}")
    if not os.path.exists(p):
        raise CloudError(f"{p}: no such file")
    if os.path.isdir(p):
        raise CloudError(f"{p}: is a directory, not a point-cloud file")
    ext = os.path.splitext(p)[1].lower()
    segments = faces = None
    try:
        if ext == ".ply":
            points, normals, segments, faces = _load_ply(p, colour_segments)
        elif ext == ".xyz":
            points, normals = _load_xyz(p)
        elif ext == ".pcd":
            points, normals = _load_pcd(p)
        elif ext in (".obj", ".off", ".stl"):
            points, normals, faces = _load_trimesh(p, ext)
        else:
            raise CloudError(
                f"{p}: unknown file extension {ext or '(none)'!r}; supported: "
                + ", ".join(SUPPORTED_EXTENSIONS)
            )
    except OSError as e:
        raise CloudError(f"{p}: cannot read the file ({e.strerror or e})") from None
    if len(points) == 0 and ext != ".ply" and os.path.getsize(p) > 0:
        raise CloudError(
            f"{p}: empty cloud: no points could be read (not a valid {ext} file, or it has no vertices)"
        )
    if units == "mm":
        points = points * 1e-3
    points = validate_points(points, path=p, min_points=min_points)
    extent = float((points.max(axis=0) - points.min(axis=0)).max())
    if units == "m" and extent > _MM_EXTENT_M:
        warnings.warn(
            f"{p}: the cloud is {extent:.4g} m across, which looks like millimetres; "
            f"load it with units='mm' (command line: --units mm)",
            UnitsWarning,
            stacklevel=2,
        )
    if units == "mm" and extent < _M_EXTENT_AS_MM:
        warnings.warn(
            f"{p}: loaded as millimetres the cloud is only {extent * 1e3:.3g} mm across; "
            f"its coordinates are probably metres already (drop units='mm' / --units mm)",
            UnitsWarning,
            stacklevel=2,
        )
    normals, estimated = _finish_normals(points, normals, faces, estimate_normals)
    return PointCloud(points, normals, segments, faces, p, estimated)


def load_segments(path: str | os.PathLike, **kw: Any) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Load a file and split it by segment: ``[(segment id, points (M, 3), normals (M, 3)), ...]``.

    Sorted by id. A file without segment ids, or with a single id, gives one segment (id 0
    when there are no ids). Keyword arguments go to :func:`load_cloud`.
    """
    cloud = load_cloud(path, **kw)
    if cloud.segments is None:
        return [(0, cloud.points, cloud.normals)]
    out = []
    for sid in np.unique(cloud.segments):
        m = cloud.segments == sid
        out.append((int(sid), cloud.points[m], cloud.normals[m]))
    return out


def find_data_dir() -> Path | None:
    """The shared data directory (``$PTOOL_DATA``, else ``<repo>/../shared/data``), or None."""
    env = os.environ.get("PTOOL_DATA")
    cand = Path(env) if env else Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
    cand = cand.resolve()
    return cand if cand.is_dir() else None


# --------------------------------------------------------------------------------------
# labels

_LABEL_KEYS = {
    "name": "name", "tool": "name",
    "mass_kg": "mass_kg", "mass (kg)": "mass_kg", "mass": "mass_kg",
    "score": "score", "mass_g": "mass_g", "mass (g)": "mass_g", "id": "id",
}  # fmt: skip
_POSITIONAL = ("name", "mass_kg", "score", "mass_g")


def _num(s: str, kind: type, path: str, row: int, col: str) -> Any:
    s = s.strip()
    if s == "":
        return None
    try:
        return kind(float(s)) if kind is int else kind(s)
    except ValueError:
        raise CloudError(f"{path}: row {row}: {col} {s!r} is not a number") from None


def load_labels(csv_path: str | os.PathLike) -> list[dict]:
    """Read a label CSV into ``[{"name": str, "mass_kg": float | None, "score": int | None, ...}]``.

    Accepts headerless ``name,mass_kg,score[,mass_g]`` (ToolWeb) and headed
    ``tool,mass_kg,score`` (ToolKinect / ToolArtec) files, and the headed
    ``ID,Tool,Mass (kg)`` masses file (keys ``id``, ``name``, ``mass_kg``). Empty cells
    give None; ``score`` is an int, masses are kilograms (``mass_g`` grams).
    """
    p = os.fspath(csv_path)
    if not os.path.isfile(p):
        raise CloudError(f"{p}: no such file")
    with open(p, newline="", encoding="utf-8-sig") as fh:
        rows = [r for r in csv.reader(fh) if any(c.strip() for c in r)]
    if not rows:
        return []
    first = [c.strip().lower() for c in rows[0]]
    if any(c in _LABEL_KEYS for c in first) and "name" in {_LABEL_KEYS.get(c) for c in first}:
        keys = [_LABEL_KEYS.get(c, c) for c in first]
        rows = rows[1:]
        start = 2
    else:
        keys = list(_POSITIONAL[: len(rows[0])]) + [f"col{i}" for i in range(len(_POSITIONAL), len(rows[0]))]
        start = 1
    out = []
    for r, row in enumerate(rows, start=start):
        d: dict[str, Any] = {}
        for key, val in zip(keys, row):
            if key == "name":
                d[key] = val.strip()
            elif key in ("mass_kg", "mass_g"):
                d[key] = _num(val, float, p, r, key)
            elif key in ("score", "id"):
                d[key] = _num(val, int, p, r, key)
            else:
                d[key] = val.strip()
        if not d.get("name"):
            raise CloudError(f"{p}: row {r} has no tool name")
        d.setdefault("mass_kg", None)
        d.setdefault("score", None)
        out.append(d)
    return out


def _norm_name(name: str) -> str:
    base = os.path.basename(str(name).strip())
    stem, ext = os.path.splitext(base)
    if ext.lower() in SUPPORTED_EXTENSIONS:
        base = stem
    return base.lower()


def match_label_name(name: str, names: Sequence[str]) -> str | None:
    """The entry of ``names`` that ``name`` refers to, or None.

    Compares case-insensitively, ignoring directories and a point-cloud extension
    (``Bowl_4_3dwh`` matches ``bowl_4_3dwh.ply``). An exact match wins over a normalised one.
    """
    if name in names:
        return name
    key = _norm_name(name)
    for cand in names:
        if _norm_name(cand) == key:
            return cand
    return None
