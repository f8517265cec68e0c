"""sims_mjx shared layer: examples, tool geometry, engines, simulate, resumable labelling."""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest

import ptool_jax as pt
import sims_mjx
from sims_mjx import EXAMPLE_TOOLS, TASK_NAMES, simulate, task_rotation, tool_geometry
from sims_mjx import _label, _simulate
from sims_mjx._calibration import thresholds
from sims_mjx._engines import SignatureError, check_signatures, rollout_mjx, rollout_mujoco
from sims_mjx.tasks import hammering_nail as H

MASSES = {"hammer": 0.5, "chopstick": 0.005, "plastic_spatula": 0.03, "spatula": 0.12, "pencil": 0.006,
          "rolling_pin": 0.5, "bottle": 0.5, "fork": 0.04, "knife": 0.08, "bowl": 0.2, "ladle": 0.1}


def _quat2mat(q):
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


def _sdf(tg, P):
    """Distance of points ``P`` to the union of the active primitives (negative inside)."""
    d = np.full(len(P), np.inf)
    for i in np.nonzero(tg.active)[0]:
        loc = (P - tg.pos[i]) @ _quat2mat(tg.quat[i])
        s = tg.size[i]
        if tg.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX:
            q = np.abs(loc) - s
            di = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)
        else:
            z = np.clip(loc[:, 2], -s[1], s[1])
            di = np.linalg.norm(loc - np.stack([0 * z, 0 * z, z], 1), axis=1) - s[0]
        d = np.minimum(d, di)
    return d


def _surface(v, R, n=600):
    p = pt.PTool.from_vector(v)
    k = jax.random.key(0)
    pts = np.concatenate([np.asarray(pt.sample_surface(p.grasp, k, n).points),
                          np.asarray(pt.sample_surface(p.action, k, n).points)])
    return pts @ R.T


def test_examples_render_with_stated_mass():
    assert set(MASSES) == set(EXAMPLE_TOOLS)
    for name, v in EXAMPLE_TOOLS.items():
        assert v.shape == (25,)
        mp = pt.PTool.from_vector(v).mass_properties()
        assert float(mp.volume) > 0, name
        assert float(mp.mass) == pytest.approx(MASSES[name]), name
        assert np.all(np.linalg.eigvalsh(np.asarray(mp.inertia)) > 0), name
    # single-part tools repeat the SQ, ga_vec 0
    for name in ("chopstick", "pencil", "rolling_pin", "bowl"):
        v = EXAMPLE_TOOLS[name]
        assert np.allclose(v[0:9], v[9:18]) and np.allclose(v[18:24], 0)
    # blades: the action's local z (blade normal) is the thin axis
    for name in ("spatula", "plastic_spatula", "knife"):
        assert EXAMPLE_TOOLS[name][11] < 0.1 * EXAMPLE_TOOLS[name][9:11].min()


@pytest.mark.parametrize("task", ["hammering_nail", "lifting_pancake", "scooping_grains"])
def test_task_rotation_aligns_action_and_centres(task):
    a, c = (np.array(x) for x in sims_mjx.TASK_DIRECTIONS[task])
    for name, v in EXAMPLE_TOOLS.items():
        R = task_rotation(v, task)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        A = R @ np.asarray(pt.euler_zyz_to_matrix(v[21:24]))
        assert np.allclose(A[:, 2], a, atol=1e-9), name
        ga = R @ v[18:21]
        perp = ga - (ga @ a) * a
        if np.linalg.norm(perp) > 1e-6:
            assert perp @ c / np.linalg.norm(perp) == pytest.approx(1.0), name


def test_task_rotation_degenerate_is_deterministic():
    v = EXAMPLE_TOOLS["chopstick"].copy()
    R1, R2 = task_rotation(v, "hammering_nail"), task_rotation(v, "hammering_nail")
    assert np.array_equal(R1, R2)
    v[18:21] = [0, 0, 0.05]  # parallel to the action axis
    R = task_rotation(v, "hammering_nail")
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("name", ["hammer", "chopstick", "spatula", "knife", "pencil", "ladle", "bowl"])
def test_primitives_cover_the_sq_surface(name):
    v = EXAMPLE_TOOLS[name]
    tg = tool_geometry(v, "lifting_pancake")
    R = task_rotation(v, "lifting_pancake")
    P = _surface(v, R)
    d = np.abs(_sdf(tg, P))
    assert np.percentile(d, 95) < 0.006 and d.max() < 0.008, (np.percentile(d, 95), d.max())
    # primitives stay near the SQs: their bounding box hugs the surface points' bounding box
    assert np.all(tg.lower > P.min(0) - 0.008) and np.all(tg.upper < P.max(0) + 0.008)


def test_geometry_mass_properties_and_layout():
    types = None
    for name, v in EXAMPLE_TOOLS.items():
        tg = tool_geometry(v, "hammering_nail")
        mp = pt.PTool.from_vector(v).mass_properties()
        R = task_rotation(v, "hammering_nail")
        assert tg.mass == pytest.approx(float(mp.mass))
        assert np.allclose(tg.com, R @ np.asarray(mp.com), atol=1e-12)
        assert np.allclose(tg.inertia, R @ np.asarray(mp.inertia) @ R.T, atol=1e-15)
        assert np.allclose(tg.action_axes[:, 2], [1, 0, 0], atol=1e-9)
        assert len(tg.geom_type) == H.N_TOOL_GEOMS and tg.active.sum() == H.N_TOOL_GEOMS // 2
        if types is None:
            types = tg.geom_type.copy()
        assert np.array_equal(tg.geom_type, types), "geom type per slot must not depend on the tool"
        assert np.all(tg.size[~tg.active] <= 1e-4)
    with pytest.raises(ValueError, match="multiple of 4"):
        tool_geometry(EXAMPLE_TOOLS["hammer"], "hammering_nail", n_geoms=10)


def _models(names, task_mod=H):
    from sims_mjx._geometry import tool_geometries

    return [task_mod.build_spec(tg, np.zeros(6)).compile() for tg in tool_geometries(
        np.stack([EXAMPLE_TOOLS[n] for n in names]), task_mod.NAME)]


def test_signatures_equal_across_tools_and_mismatch_raises():
    ms = _models(["hammer", "chopstick", "bowl"])
    check_signatures(ms)
    other = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body>"
                                           "</worldbody></mujoco>")
    with pytest.raises(SignatureError):
        check_signatures([ms[0], other])


@pytest.mark.parametrize("task", TASK_NAMES)
def test_different_tools_share_one_batched_mjx_model(task):
    # MJX keeps some fields static (numpy), e.g. site sizes: a tool-dependent value there
    # would make every tool its own compilation and keep a batch from sharing a vmap
    from sims_mjx._engines import _batch_models
    from sims_mjx.tasks import get_task

    mod = get_task(task)
    models = _models(["hammer", "bowl", "knife"], mod)
    check_signatures(models)
    _batch_models(models)  # raises SignatureError on a static difference


def test_engines_agree_on_hammering():
    names = ["hammer", "chopstick", "plastic_spatula", "spatula"]
    ms = _models(names)
    u = np.stack([H.controls(m) for m in ms])
    c = rollout_mujoco(ms, u, H.N_STEPS, H.RECORD_EVERY)
    # in chunks of 3 (the last one padded), as batches above MJX_CHUNK run: each row must
    # still be its own tool's rollout
    j = rollout_mjx(ms, u, H.N_STEPS, H.RECORD_EVERY, chunk=3)
    assert c.qpos.shape == j.qpos.shape == (4, H.N_STEPS // H.RECORD_EVERY + 1, ms[0].nq)
    # identical start (mj_resetData + mj_forward) and a smooth free swing before the impact
    assert np.allclose(c.qpos[:, :20], j.qpos[:, :20], atol=1e-6)
    cat = []
    for tr in (c, j):
        out = np.array([H.measure(ms[i], tr.qpos[i], tr.qvel[i], tr.sensordata[i]).output for i in range(4)])
        cat.append(_simulate.categorize(out, thresholds("hammering_nail")))
        assert np.all(np.isfinite(out))
    assert np.array_equal(cat[0], cat[1]), cat


def test_batching_and_seed_determinism():
    V = np.stack([EXAMPLE_TOOLS[n] for n in ("hammer", "spatula", "pencil")])
    together = simulate(V, "hammering_nail", runs=2, seed=3)
    alone = [simulate(V[k], "hammering_nail", runs=2, seed=3) for k in range(3)]
    assert np.array_equal(together.runs, np.concatenate([a.runs for a in alone]))
    again = simulate(V, "hammering_nail", runs=2, seed=3, batch_size=2)
    assert np.array_equal(together.runs, again.runs)
    p0, p1 = _simulate.perturbations(V[0], 3, 0), _simulate.perturbations(V[0], 3, 1)
    assert np.all(p0[0] == 0) and not np.allclose(p0[1:], p1[1:])
    assert np.all(np.abs(p0[:, :3]) <= _simulate.PERTURB_POS_M)


def test_failures_are_flagged_not_scored(monkeypatch):
    m = _models(["hammer"])[0]
    T = H.N_STEPS // H.RECORD_EVERY + 1
    qp, qv, sd = np.zeros((T, m.nq)), np.zeros((T, m.nv)), np.zeros((T, 0))
    r = H.measure(m, qp, qv, sd)
    assert r.failed and r.reason == "no contact" and np.isnan(r.output)
    qp[5, 0] = np.nan
    assert H.measure(m, qp, qv, sd).reason == "nan"
    calls = {"n": 0}
    real = H.measure

    def flaky(model, *a):
        calls["n"] += 1
        ms = real(model, *a)
        return ms._replace(output=float("nan"), failed=True, reason="blow-up") if calls["n"] % 2 else ms

    monkeypatch.setattr(H, "measure", flaky)
    res = simulate(np.stack([EXAMPLE_TOOLS["hammer"]]), "hammering_nail", runs=3)
    assert not res.failed[0] and np.isnan(res.runs[0, [0, 2]]).all() and res.output[0] == res.runs[0, 1]
    assert "run 1: blow-up" in res.reasons[0]
    monkeypatch.setattr(H, "measure", lambda *a: sims_mjx.Measurement(float("nan"), True, "no contact"))
    res = simulate(EXAMPLE_TOOLS["hammer"], "hammering_nail", runs=2)
    assert res.failed[0] and np.isnan(res.output[0]) and res.category[0] == 0


def test_input_validation():
    v = EXAMPLE_TOOLS["hammer"]
    with pytest.raises(ValueError, match="unknown task"):
        simulate(v, "juggling")
    with pytest.raises(ValueError, match=r"\(K, 25\)"):
        simulate(np.zeros((2, 24)), "hammering_nail")
    bad = v.copy()
    bad[24] = 0
    with pytest.raises(ValueError, match="mass"):
        simulate(bad, "hammering_nail")
    bad = v.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        simulate(bad, "hammering_nail")
    with pytest.raises(ValueError, match="engine"):
        simulate(v, "hammering_nail", engine="gazebo")


def test_label_resumes_without_recomputing(tmp_path, monkeypatch):
    V = np.stack([EXAMPLE_TOOLS[n] for n in ("hammer", "chopstick", "spatula", "pencil", "fork")])
    seen = []
    real = _label.simulate

    def counting(v, *a, **k):
        seen.append(len(v))
        return real(v, *a, **k)

    monkeypatch.setattr(_label, "simulate", counting)
    out = str(tmp_path / "lab")
    r1 = _label.label_ptools(V, "hammering_nail", out, chunk=2, runs=1, progress=False)
    assert seen == [2, 2, 1]
    (tmp_path / "lab" / "chunk_00001.npz").unlink()  # an interrupted job lost its last chunk
    r2 = _label.label_ptools(V, "hammering_nail", out, chunk=2, runs=1, progress=False)
    assert seen == [2, 2, 1, 2]
    assert np.array_equal(r1.runs, r2.runs) and len(r2.output) == 5
    assert np.array_equal(r1.runs, simulate(V, "hammering_nail", runs=1).runs)
    with pytest.raises(ValueError, match="seed"):
        _label.label_ptools(V, "hammering_nail", out, chunk=2, runs=1, seed=1, progress=False)
