"""Tests for ptool_jax._io: loading every data file, round trips, bad inputs, labels."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from ptool_jax._io import (
    SUPPORTED_EXTENSIONS,
    CloudError,
    PointCloud,
    UnitsWarning,
    find_data_dir,
    load_cloud,
    load_labels,
    load_segments,
    match_label_name,
    validate_points,
)

DATA = find_data_dir()
CLOUD_DIRS = ("toolweb/meshes", "toolkinect/clouds", "toolartec_dev/clouds")

# Label names in the ToolWeb CSVs that have no mesh file under toolweb/meshes (checked by
# hand against the data). hammering_nail.csv numbers the forks/knives/spoons and bowls
# differently from lifting_pancake.csv / scooping_grains.csv (same masses under other
# names), so even some names that do match a mesh refer to a different tool in one of
# the files (e.g. tablefork_10: 0.1397 kg in hammering, 0.1115 kg in lifting).
TOOLWEB_UNMATCHED = {
    "hammering_nail.csv": {
        "Spoon_11_3dwh.ply", "Tablefork_1_3dwh.ply", "Tablefork_6_3dwh.ply",
        "Tablefork_7_3dwh.ply", "Tablefork_8_3dwh.ply", "Tablefork_9_3dwh.ply",
        "Tableknife_9_3dwh.ply", "Tableknife_10_3dwh.ply",
    },
    "lifting_pancake.csv": {"bowl_10_3dwh.ply", "bowl_3dwh.ply", "bowl_9_3dwh.ply"},
    "scooping_grains.csv": {"bowl_10_3dwh", "bowl_3dwh", "bowl_9_3dwh", "vase_1_3dwh"},
}  # fmt: skip


def need_data() -> Path:
    if DATA is None:
        pytest.skip("shared data directory not found (set PTOOL_DATA or add ../shared/data)")
    return DATA


# --------------------------------------------------------------------------------------
# writers used by the round-trip and bad-input tests


def write_ply(
    path: Path,
    points: np.ndarray,
    *,
    normals: np.ndarray | None = None,
    segm: np.ndarray | None = None,
    faces: np.ndarray | None = None,
    binary: bool = False,
    dtype: str = "double",
) -> Path:
    n = len(points)
    props = [("x", dtype), ("y", dtype), ("z", dtype)]
    cols = [points[:, 0], points[:, 1], points[:, 2]]
    if segm is not None:
        props.append(("segm", "int"))
        cols.append(segm)
    if normals is not None:
        props += [("nx", dtype), ("ny", dtype), ("nz", dtype)]
        cols += [normals[:, 0], normals[:, 1], normals[:, 2]]
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", f"element vertex {n}"]
    head += [f"property {t} {name}" for name, t in props]
    if faces is not None:
        head += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    head.append("end_header")
    header = ("\n".join(head) + "\n").encode()
    np_t = {"double": "<f8", "float": "<f4", "int": "<i4"}
    if binary:
        vdt = np.dtype([(name, np_t[t]) for name, t in props])
        vert = np.zeros(n, vdt)
        for (name, _), c in zip(props, cols):
            vert[name] = c
        body = vert.tobytes()
        if faces is not None:
            fdt = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
            fa = np.zeros(len(faces), fdt)
            fa["n"] = 3
            fa["i"] = faces
            body += fa.tobytes()
    else:
        lines = [
            " ".join(repr(int(c[i])) if t == "int" else repr(float(c[i])) for (_, t), c in zip(props, cols))
            for i in range(n)
        ]
        if faces is not None:
            lines += ["3 " + " ".join(str(int(j)) for j in f) for f in faces]
        body = ("\n".join(lines) + "\n").encode() if lines else b""
    path.write_bytes(header + body)
    return path


def blob(n: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points on an elongated ellipsoid (tool-sized, metres) and their outward unit normals."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    axes = np.array([0.12, 0.03, 0.015])
    pts = d * axes + np.array([0.01, -0.02, 0.3])
    nrm = d / axes
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return pts, nrm


def ico_mesh() -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


# --------------------------------------------------------------------------------------
# every data file


@pytest.mark.parametrize("sub", CLOUD_DIRS)
def test_data_files_load(sub: str) -> None:
    root = need_data() / sub
    files = sorted(root.glob("*.ply"))
    if not files:
        pytest.skip(f"no PLY files under {root}")
    multi = 0
    for f in files:
        c = load_cloud(f)
        assert isinstance(c, PointCloud) and c.path == str(f)
        n = len(c.points)
        assert n > 0 and c.points.shape == (n, 3) and c.points.dtype == np.float64, f.name
        assert np.isfinite(c.points).all(), f.name
        assert c.normals.shape == (n, 3) and np.isfinite(c.normals).all(), f.name
        np.testing.assert_allclose(np.linalg.norm(c.normals, axis=1), 1.0, atol=1e-9, err_msg=f.name)
        extent = c.points.max(axis=0) - c.points.min(axis=0)
        assert 0.01 < extent.max() < 2.0, f"{f.name}: extent {extent} m"
        if c.faces is not None:
            assert c.faces.ndim == 2 and c.faces.shape[1] == 3 and c.faces.dtype == np.int64
            assert c.faces.min() >= 0 and c.faces.max() < n, f.name
        if c.segments is not None:
            assert c.segments.shape == (n,) and c.segments.dtype == np.int64
            multi += len(np.unique(c.segments)) > 1
        if sub == "toolkinect/clouds":
            assert c.segments is None and c.faces is not None, f.name
    if sub == "toolweb/meshes":
        # 97 of the 116 are segmented into >1 part (bowls, plates, chopsticks are one part)
        assert multi >= 0.75 * len(files), f"only {multi}/{len(files)} meshes have >1 segment"


def test_toolweb_segment_ids_from_file() -> None:
    root = need_data() / "toolweb/meshes"
    f = root / "bottle_10_3dwh.ply"
    if not f.exists():
        pytest.skip("bottle_10_3dwh.ply absent")
    segs = load_segments(f)
    assert [s for s, _, _ in segs] == [1, 2]
    assert sum(len(p) for _, p, _ in segs) == len(load_cloud(f).points)
    for _, p, nrm in segs:
        assert p.shape == nrm.shape and len(p) > 0


def test_kinect_zero_normals_are_reestimated() -> None:
    f = need_data() / "toolkinect/clouds/servingspoon_kinect.ply"
    if not f.exists():
        pytest.skip("servingspoon_kinect.ply absent")
    c = load_cloud(f)  # most of its file normals are (0, 0, 0)
    np.testing.assert_allclose(np.linalg.norm(c.normals, axis=1), 1.0, atol=1e-9)


# --------------------------------------------------------------------------------------
# round trips


def test_roundtrip_ascii_ply_with_segm(tmp_path: Path) -> None:
    pts, faces = ico_mesh()
    segm = (pts[:, 2] > 0).astype(np.int64) + 3
    f = write_ply(tmp_path / "seg.ply", pts, segm=segm, faces=faces)
    c = load_cloud(f)
    np.testing.assert_array_equal(c.points, pts)
    np.testing.assert_array_equal(c.segments, segm)
    np.testing.assert_array_equal(c.faces, faces)
    # no normals in the file: face normals, outward on a sphere
    assert np.all(np.einsum("ij,ij->i", c.normals, pts) > 0)
    segs = load_segments(f)
    assert [s for s, _, _ in segs] == [3, 4]
    np.testing.assert_array_equal(segs[1][1], pts[segm == 4])


def test_roundtrip_binary_ply_with_normals(tmp_path: Path) -> None:
    pts, nrm = blob()
    f = write_ply(tmp_path / "bin.ply", pts, normals=nrm * 2.5, binary=True)  # not unit in file
    c = load_cloud(f)
    np.testing.assert_array_equal(c.points, pts)
    np.testing.assert_allclose(c.normals, nrm, atol=1e-12)
    assert c.segments is None and c.faces is None
    f32 = write_ply(tmp_path / "bin32.ply", pts, normals=nrm, binary=True, dtype="float")
    np.testing.assert_array_equal(load_cloud(f32).points, pts.astype(np.float32).astype(np.float64))


def test_roundtrip_ply_without_faces_or_normals(tmp_path: Path) -> None:
    pts, nrm = blob(500, seed=1)
    f = write_ply(tmp_path / "bare.ply", pts)
    c = load_cloud(f)
    np.testing.assert_array_equal(c.points, pts)
    assert c.faces is None and c.segments is None
    np.testing.assert_allclose(np.linalg.norm(c.normals, axis=1), 1.0, atol=1e-9)
    cos = np.einsum("ij,ij->i", c.normals, nrm)
    assert np.median(np.abs(cos)) > 0.95  # PCA normals follow the surface
    assert np.mean(cos > 0) > 0.9  # and point outwards
    assert c.normals_estimated  # ... by a guess that is wrong inside cavities: projection ignores them
    raw = load_cloud(f, estimate_normals=False)
    np.testing.assert_array_equal(raw.normals, 0.0)
    assert not raw.normals_estimated
    assert not load_cloud(write_ply(tmp_path / "n.ply", pts, normals=nrm)).normals_estimated


def test_roundtrip_xyz(tmp_path: Path) -> None:
    pts, nrm = blob(200, seed=2)
    f = tmp_path / "cloud.xyz"
    f.write_text("\n".join(" ".join(repr(float(v)) for v in (*p, *q)) for p, q in zip(pts, nrm)) + "\n")
    c = load_cloud(f)
    np.testing.assert_array_equal(c.points, pts)
    np.testing.assert_allclose(c.normals, nrm, atol=1e-12)
    g = tmp_path / "plain.xyz"
    g.write_text("\n".join(" ".join(repr(float(v)) for v in p) for p in pts))
    np.testing.assert_array_equal(load_cloud(g).points, pts)


def test_roundtrip_obj(tmp_path: Path) -> None:
    pts, faces = ico_mesh()
    f = tmp_path / "mesh.obj"
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in pts.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces.tolist()]
    f.write_text("\n".join(lines) + "\n")
    c = load_cloud(f)
    np.testing.assert_array_equal(c.points, pts)
    np.testing.assert_array_equal(c.faces, faces)
    assert np.all(np.einsum("ij,ij->i", c.normals, pts) > 0)


def test_file_normals_with_mixed_signs_follow_the_faces(tmp_path: Path) -> None:
    pts, faces = ico_mesh()
    out = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    sign = np.where(np.random.default_rng(3).random(len(pts)) < 0.3, -1.0, 1.0)
    f = write_ply(tmp_path / "mixed.ply", pts, normals=out * sign[:, None], faces=faces)
    c = load_cloud(f)
    np.testing.assert_allclose(c.normals, out, atol=1e-12)  # majority (outward) sign kept


# --------------------------------------------------------------------------------------
# bad inputs


def expect_error(path: Path, *words: str, **kw) -> str:
    with pytest.raises(CloudError) as ei:
        load_cloud(path, **kw)
    msg = str(ei.value)
    assert path.name in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def test_missing_file(tmp_path: Path) -> None:
    expect_error(tmp_path / "nope.ply", "no such file")


def test_empty_cloud(tmp_path: Path) -> None:
    f = write_ply(tmp_path / "empty.ply", np.zeros((0, 3)))
    expect_error(f, "empty")
    g = write_ply(tmp_path / "emptybin.ply", np.zeros((0, 3)), binary=True)
    expect_error(g, "empty")


def test_too_few_points(tmp_path: Path) -> None:
    pts, _ = blob(5)
    f = write_ply(tmp_path / "few.ply", pts)
    expect_error(f, "too few points", "5 points", "at least 20")
    assert len(load_cloud(f, min_points=4).points) == 5


def test_nan_coordinates(tmp_path: Path) -> None:
    pts, _ = blob(50)
    pts[[3, 7], 1] = np.nan
    pts[9, 0] = np.inf
    f = write_ply(tmp_path / "nan.ply", pts, binary=True)
    expect_error(f, "NaN", "3 of 50 points")
    g = write_ply(tmp_path / "nan_ascii.ply", pts)
    expect_error(g, "NaN")


def test_planar_cloud(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    uv = rng.uniform(-0.1, 0.1, size=(100, 2))
    pts = np.c_[uv, 0.3 * uv[:, 0] - 0.2 * uv[:, 1] + 0.05]  # a tilted plane
    expect_error(write_ply(tmp_path / "plane.ply", pts), "planar")


def test_collinear_cloud(tmp_path: Path) -> None:
    t = np.linspace(-0.1, 0.2, 60)[:, None]
    pts = np.array([0.01, 0.02, 0.03]) + t * np.array([1.0, -2.0, 0.5])
    expect_error(write_ply(tmp_path / "line.ply", pts), "collinear")
    same = np.tile([[0.1, 0.2, 0.3]], (40, 1))
    expect_error(write_ply(tmp_path / "same.ply", same), "identical")


@pytest.mark.parametrize(
    "header",
    [
        b"not a ply file\n",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n",  # no end_header
        b"ply\nformat ascii 1.0\nelement vertex lots\nproperty float x\nend_header\n",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty quaternion x\nend_header\n",
        b"ply\nformat zip 1.0\nelement vertex 3\nproperty float x\nend_header\n",
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float u\nproperty float v\nend_header\n",
    ],
)
def test_corrupt_header(tmp_path: Path, header: bytes) -> None:
    f = tmp_path / "corrupt.ply"
    f.write_bytes(header + b"1 2 3\n4 5 6\n7 8 9\n")
    expect_error(f, "corrupt PLY header")


def test_truncated_binary_body(tmp_path: Path) -> None:
    pts, nrm = blob(100)
    f = write_ply(tmp_path / "trunc.ply", pts, normals=nrm, binary=True)
    f.write_bytes(f.read_bytes()[:-200])
    expect_error(f, "truncated")


def test_unknown_extension(tmp_path: Path) -> None:
    f = tmp_path / "cloud.foo"
    f.write_text("0 0 0\n")
    msg = expect_error(f, "unknown file extension", "'.foo'")
    for ext in SUPPORTED_EXTENSIONS:
        assert ext in msg


def test_validate_points_api() -> None:
    with pytest.raises(CloudError, match=r"\(N, 3\).*\(10, 2\)"):
        validate_points(np.zeros((10, 2)))
    with pytest.raises(CloudError, match="empty"):
        validate_points(np.zeros((0, 3)))
    with pytest.raises(CloudError, match="x.ply.*too few"):
        validate_points(np.random.default_rng(0).normal(size=(3, 3)), path="x.ply")
    pts, _ = blob()
    out = validate_points(pts.astype(np.float32))
    assert out.dtype == np.float64 and out.shape == pts.shape


def test_units_mm(tmp_path: Path) -> None:
    pts, nrm = blob(300, seed=5)
    f = write_ply(tmp_path / "in_mm.ply", pts * 1000.0, normals=nrm, binary=True)
    with pytest.warns(UnitsWarning, match="millimetres.*units='mm'"):
        load_cloud(f)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnitsWarning)
        c = load_cloud(f, units="mm")
    np.testing.assert_allclose(c.points, pts, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c.normals, nrm, atol=1e-12)
    with pytest.raises(CloudError, match="units"):
        load_cloud(f, units="cm")
    # the opposite mistake: a cloud already in metres loaded as millimetres
    g = write_ply(tmp_path / "in_m.ply", pts, normals=nrm, binary=True)
    with pytest.warns(UnitsWarning, match="probably metres"):
        load_cloud(g, units="mm")


# --------------------------------------------------------------------------------------
# data dir and labels


def test_find_data_dir_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PTOOL_DATA", str(tmp_path))
    assert find_data_dir() == tmp_path.resolve()
    monkeypatch.setenv("PTOOL_DATA", str(tmp_path / "absent"))
    assert find_data_dir() is None


def test_match_label_name() -> None:
    names = ["bowl_4_3dwh.ply", "hammer_1_3dwh.ply", "Pliers_artec.ply"]
    assert match_label_name("Bowl_4_3dwh.ply", names) == "bowl_4_3dwh.ply"
    assert match_label_name("bowl_4_3dwh", names) == "bowl_4_3dwh.ply"
    assert match_label_name("pliers_artec", names) == "Pliers_artec.ply"
    assert match_label_name("hammer_1_3dwh.ply", names) == "hammer_1_3dwh.ply"
    assert match_label_name("hammer_11_3dwh", names) is None


def test_load_labels_formats(tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text("Bowl_4_3dwh.ply,0.2694,2,269.4\nspoon_1_3dwh.ply,0.0542,3,54.2\n")
    assert load_labels(a) == [
        {"name": "Bowl_4_3dwh.ply", "mass_kg": 0.2694, "score": 2, "mass_g": 269.4},
        {"name": "spoon_1_3dwh.ply", "mass_kg": 0.0542, "score": 3, "mass_g": 54.2},
    ]
    b = tmp_path / "b.csv"
    b.write_text("tool,mass_kg,score\nhammer_kinect,0.842,4\n")
    assert load_labels(b) == [{"name": "hammer_kinect", "mass_kg": 0.842, "score": 4}]
    bad = tmp_path / "bad.csv"
    bad.write_text("tool,mass_kg,score\nhammer,heavy,4\n")
    with pytest.raises(CloudError, match="bad.csv.*heavy"):
        load_labels(bad)
    with pytest.raises(CloudError, match="no such file"):
        load_labels(tmp_path / "none.csv")


def test_label_csvs_load() -> None:
    root = need_data()
    csvs = sorted(root.glob("*/labels/*.csv")) + sorted(root.glob("*/labels_*.csv"))
    assert csvs
    for f in csvs:
        rows = load_labels(f)
        assert rows, f.name
        for r in rows:
            assert r["name"]
            if f.name != "masses_by_source_name.csv":
                assert r["score"] in (1, 2, 3, 4), (f.name, r)
                assert r["mass_kg"] is not None and 0 < r["mass_kg"] < 5, (f.name, r)


def test_toolweb_label_names_match_meshes() -> None:
    root = need_data() / "toolweb"
    meshes = sorted(p.name for p in (root / "meshes").glob("*.ply"))
    for task, known in TOOLWEB_UNMATCHED.items():
        f = root / "labels" / task
        if not f.exists():
            continue
        unmatched = {r["name"] for r in load_labels(f) if match_label_name(r["name"], meshes) is None}
        # Case differences and missing .ply are handled; what remains are names of tools
        # that have no mesh under that name (data problem, listed above).
        assert unmatched == known, (task, unmatched ^ known)


@pytest.mark.parametrize("ds", ["toolkinect", "toolartec_dev"])
def test_scan_label_names_match_clouds(ds: str) -> None:
    root = need_data() / ds
    clouds = sorted(p.name for p in (root / "clouds").glob("*.ply"))
    for f in sorted(root.glob("labels_*.csv")):
        rows = load_labels(f)
        assert len(rows) == len(clouds), f.name
        for r in rows:
            assert match_label_name(r["name"], clouds) is not None, (f.name, r["name"])
