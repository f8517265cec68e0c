"""P-tools: the 25-number vector, features, rendering, orientations, extraction."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ptool_jax as pt
from conftest import new_programs, random_sq
from ptool_jax._superquadric import stack


def _hammer(R=np.eye(3), t=np.zeros(3)):
    """Handle and head of a hammer in a cloud frame rotated by R and moved by t."""
    e = lambda M: np.asarray(pt.matrix_to_euler_zyz(jnp.asarray(M)))  # noqa: E731
    handle = pt.Superquadric.create([0.015, 0.015, 0.12], [0.5, 1.0], e(R), t, taper=[0.1, 0.1])
    head_R = R @ np.asarray(pt.euler_zyz_to_matrix(jnp.array([0.0, np.pi / 2, 0.0])))
    head = pt.Superquadric.create([0.02, 0.02, 0.05], [0.2, 1.0], e(head_R), R @ [0, 0, 0.13] + t)
    return handle, head


def test_vector_round_trip_and_layout():
    handle, head = _hammer()
    tool = pt.PTool.from_superquadrics(handle, head, 0.45)
    v = tool.to_vector()
    assert v.shape == (pt.PTOOL_SIZE,)
    np.testing.assert_allclose(v[0:3], [0.015, 0.015, 0.12])
    np.testing.assert_allclose(v[18:21], [0, 0, 0.13], atol=1e-12)  # grasp centre -> action centre
    assert float(v[24]) == 0.45 and float(v[8]) == 0.0
    back = pt.PTool.from_vector(v)
    np.testing.assert_allclose(back.to_vector(), v, atol=1e-12)


def test_paraboloid_type_flag():
    bowl = pt.Superquadric.create([0.08, 0.08, 0.05], [1.0, 1.0], kind=pt.SUPERPARABOLOID)
    v = pt.PTool.from_superquadrics(bowl, bowl, 0.2).to_vector()
    assert float(v[8]) == -1.0 and float(v[17]) == -1.0
    assert bool(pt.PTool.from_vector(v).single_part)


def test_mass_properties_are_invariant_to_the_cloud_pose():
    ref = pt.PTool.from_superquadrics(*_hammer(), 0.45)
    f_ref = np.asarray(ref.features())
    rng = np.random.default_rng(0)
    for _ in range(5):
        R = Rotation.random(random_state=rng).as_matrix()
        tool = pt.PTool.from_superquadrics(*_hammer(R, rng.uniform(-1, 1, 3)), 0.45)
        f = np.asarray(tool.features())
        np.testing.assert_allclose(f[25:], f_ref[25:], rtol=1e-6, atol=1e-12)  # com + inertia diagonal
        np.testing.assert_allclose(f[18:21], f_ref[18:21], atol=1e-9)  # ga_vec
        # and the tool maps back onto the cloud it came from
        g, a = tool.in_cloud_frame()
        h, hd = _hammer(R, np.asarray(tool.translation))
        np.testing.assert_allclose(a.centre, hd.centre, atol=1e-9)
        np.testing.assert_allclose(pt.euler_zyz_to_matrix(a.euler_zyz), pt.euler_zyz_to_matrix(hd.euler_zyz), atol=1e-9)


def test_features_match_mass_properties_and_single_part_counts_once():
    handle, head = _hammer()
    tool = pt.PTool.from_superquadrics(handle, head, 0.45)
    f = np.asarray(tool.features())
    assert f.shape == (pt.FEATURE_SIZE,)
    com = f[25:28]
    assert 0.0 < com[2] < 0.13  # between the handle centre and the head
    one = pt.PTool.from_superquadrics(handle, handle, 0.2)
    mp = one.mass_properties()
    mp_sq = pt.mass_properties(handle.replace(centre=jnp.zeros(3), euler_zyz=jnp.zeros(3)),
                               0.2 / float(pt.volume(handle)))
    np.testing.assert_allclose(mp.inertia, mp_sq.inertia, rtol=1e-9)


def test_render_has_the_size_of_the_tool():
    tool = pt.PTool.from_superquadrics(*_hammer(), 0.45)
    pts, part = tool.render(jax.random.key(0), 500)
    ext = np.ptp(np.asarray(pts), axis=0)
    np.testing.assert_allclose(ext, [0.1, 0.04, 0.27], rtol=0.03)
    assert set(np.unique(np.asarray(part))) == {0, 1}
    R = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    tool_c = pt.PTool.from_superquadrics(*_hammer(R, np.array([1.0, 2.0, 3.0])), 0.45)
    pc, _ = tool_c.render(jax.random.key(0), 500, frame="cloud")
    np.testing.assert_allclose(np.asarray(pc).mean(0), (np.asarray(pts) @ R.T).mean(0) + [1, 2, 3], atol=0.01)


def test_alternative_orientations():
    sq = pt.Superquadric.create([0.01, 0.02, 0.05], centre=[0.1, 0.2, 0.3], euler_zyz=[0.4, 0.5, 0.6])
    alts = pt.alternative_orientations(sq)
    assert alts.scale.shape == (pt.N_ORIENTATIONS, 3)
    np.testing.assert_allclose(alts.scale[0], sq.scale)
    np.testing.assert_allclose(alts.centre, np.repeat(np.asarray(sq.centre)[None], 6, 0))
    # an ellipsoid keeps its extents in space: every alternative has the same surface
    for i in range(pt.N_ORIENTATIONS):
        a = jax.tree.map(lambda v: v[i], alts)
        p = pt.sample_surface(a, jax.random.key(i), 300).points
        np.testing.assert_allclose(jax.vmap(pt.inside_outside, (None, 0))(sq, p), 1.0, atol=1e-6)
    # and the action axis (local z) points six different ways (z, -y, +y, +x, -x, z turned)
    z = np.stack([np.asarray(pt.euler_zyz_to_matrix(alts.euler_zyz[i]))[:, 2] for i in range(6)])
    R = np.asarray(sq.rotation)
    np.testing.assert_allclose(z[1], -R[:, 1], atol=1e-9)
    np.testing.assert_allclose(z[3], R[:, 0], atol=1e-9)


def test_extraction_from_a_segmented_tool():
    handle, head = _hammer()
    p1 = np.asarray(pt.sample_surface(handle, jax.random.key(0), 1500).points)
    p2 = np.asarray(pt.sample_surface(head, jax.random.key(1), 1500).points)
    ex = pt.extract_ptools([(1, p1), (2, p2)], mass=0.45)
    assert set(zip(ex.grasp_segment, ex.action_segment)) == {(1, 2), (2, 1)}
    assert ex.vectors.shape[1] == 25 and len(ex.vectors) <= 2 * pt.N_ORIENTATIONS
    assert np.all(ex.vectors[:, 24] == 0.45)
    # the canonical p-tool (handle grasps, head acts, the fitted orientation) matches the truth
    row = np.flatnonzero((ex.grasp_segment == 1) & (ex.orientation == 0))[0]
    np.testing.assert_allclose(np.linalg.norm(ex.vectors[row, 18:21]), 0.13, rtol=0.03)
    assert np.all(ex.fit_score > 0)
    with pytest.raises(ValueError, match="mass"):
        pt.extract_ptools([(1, p1)], mass=-1.0)


def test_a_tool_with_another_segment_count_builds_no_new_program():
    # eager, the p-tools' vmap compiled 85-95 small programs per new pair count (1.8-3.8 s a
    # ToolWeb mesh, measured); they are built in fixed-size chunks now
    handle, head = _hammer()
    parts = [np.asarray(pt.sample_surface(sq, jax.random.key(i), 600).points) for i, sq in enumerate((handle, head))]
    two = pt.extract_ptools([(1, parts[0]), (2, parts[1])], mass=0.45)
    third = parts[1][:300] + np.array([0.0, 0.0, 0.08])
    with new_programs() as programs:
        three = pt.extract_ptools([(1, parts[0]), (2, parts[1]), (3, third)], mass=0.45)
    assert programs == [] and len(three.vectors) > len(two.vectors)
    # the chunked p-tools are the same as one p-tool at a time
    row = np.flatnonzero((three.grasp_segment == 1) & (three.action_segment == 2) & (three.orientation == 0))[0]
    grasp = jax.tree.map(lambda v: v[0], three.segment_sqs)
    action = jax.tree.map(lambda v: v[1], three.segment_sqs)
    np.testing.assert_allclose(three.vectors[row], pt.PTool.from_superquadrics(grasp, action, 0.45).to_vector(),
                               rtol=1e-12, atol=1e-15)


def test_single_segment_tool_gives_single_part_ptools():
    bowl = pt.Superquadric.create([0.08, 0.07, 0.05], [1.0, 1.0], kind=pt.SUPERPARABOLOID)
    p = np.asarray(pt.sample_surface(bowl, jax.random.key(0), 1500).points)
    ex = pt.extract_ptools([(0, p)], mass=0.3)
    assert np.all(ex.grasp_segment == 0) and np.all(ex.action_segment == 0)
    np.testing.assert_allclose(ex.vectors[:, 18:21], 0.0, atol=1e-12)


def test_batched_features_are_jittable_and_differentiable():
    rng = np.random.default_rng(0)
    g = stack([random_sq(rng, "tapered") for _ in range(4)])
    a = stack([random_sq(rng, "bent") for _ in range(4)])
    tools = jax.vmap(pt.PTool.from_superquadrics, (0, 0, None))(g, a, 0.3)
    f = jax.jit(jax.vmap(pt.PTool.features))(tools)
    assert f.shape == (4, 31) and np.isfinite(np.asarray(f)).all()
    grad = jax.grad(lambda s: jnp.sum(pt.PTool.from_superquadrics(s, a_, 0.3).features()[25:]), allow_int=True)
    a_ = jax.tree.map(lambda v: v[0], a)
    gr = grad(jax.tree.map(lambda v: v[0], g))
    assert np.isfinite(np.asarray(gr.scale)).all() and np.abs(np.asarray(gr.scale)).sum() > 0


# ---------------------------------------------------------------------- the authors' reference p-tools


def test_reference_ptools_round_trip_and_render_to_the_mesh_size(data_dir):
    V, names, masses = pt.load_reference_ptools()
    assert V.shape == (1564, 25) and len(names) == 116
    tools = jax.vmap(pt.PTool.from_vector)(jnp.asarray(V))
    np.testing.assert_allclose(jax.vmap(pt.PTool.to_vector)(tools), V, atol=1e-12)
    feats = np.asarray(jax.jit(jax.vmap(pt.PTool.features))(tools))
    assert np.isfinite(feats).all()
    # rendered p-tools are as large as the tools they came from: compare with the meshes
    import glob
    import os

    mesh_files = {os.path.basename(f).lower(): f for f in glob.glob(str(data_dir / "toolweb/meshes/*.ply"))}
    m = __import__("scipy.io").io.loadmat(str(data_dir / "toolweb/reference/extracted_ptools_22-Nov-2017.mat"))
    per_tool = np.ravel(m["ptools"])
    checked, ratios = 0, []
    for name, block in zip(names, per_tool):
        f = mesh_files.get(name.lower())
        if f is None or block.size == 0:
            continue
        size = np.linalg.norm(np.ptp(pt.load_cloud(f, estimate_normals=False).points, axis=0))
        p = pt.PTool.from_vector(jnp.asarray(np.asarray(block, np.float64)[0]))
        pts, _ = p.render(jax.random.key(0), 400)
        ratios.append(np.linalg.norm(np.ptp(np.asarray(pts), axis=0)) / size)
        checked += 1
        if checked >= 25:
            break
    ratios = np.array(ratios)
    assert checked >= 20
    # the p-tool is two SQs fitted to the tool's segments: its size is the tool's size
    assert 0.8 < np.median(ratios) < 1.25, ratios
