"""hammering_nail and lifting_pancake make physical sense with hand-built tools."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sims_mjx import EXAMPLE_TOOLS, simulate
from sims_mjx.tasks import hammering_nail as H
from sims_mjx.tasks import lifting_pancake as L


def _v(*names):
    return np.stack([EXAMPLE_TOOLS[n] for n in names])


def test_hammer_drives_the_nail_deeper():
    r = simulate(_v("hammer", "chopstick", "plastic_spatula"), "hammering_nail")
    assert not r.failed.any(), r.reasons
    hammer, chop, plastic = r.output
    assert hammer > 3 * chop and hammer > 3 * plastic, r.output
    assert 1e-4 < hammer < H.NAIL_TRAVEL  # a few mm, like the original's scale
    # calibrated thresholds (ToolWeb): the hammer is never in a lower category than the others
    assert r.category[0] >= max(r.category[1], r.category[2]) and r.category[0] >= 2


def test_spatula_lifts_the_pancake_better_than_a_pencil():
    r = simulate(_v("spatula", "pencil"), "lifting_pancake")
    assert not r.failed.any(), r.reasons
    spatula, pencil = r.output
    assert spatula > 2.0 > 1.0 > pencil, r.output  # lifted flat vs. left behind
    assert r.category[0] > r.category[1] == 1  # with the calibrated thresholds
    assert np.all((r.runs[np.isfinite(r.runs)] >= 0) & (r.runs[np.isfinite(r.runs)] <= 3))


def test_lifting_scene_has_only_the_intended_contacts():
    import mujoco

    from sims_mjx import tool_geometry

    m = L.build_spec(tool_geometry(EXAMPLE_TOOLS["spatula"], L.NAME), np.zeros(6)).compile()
    names = [m.geom(i).name for i in range(m.ngeom)]
    ids = {n: i for i, n in enumerate(names)}
    def pair(a, b):
        return bool((m.geom_contype[a] & m.geom_conaffinity[b]) | (m.geom_contype[b] & m.geom_conaffinity[a]))
    assert pair(ids["tool_g0"], ids["pancake_c"]) and pair(ids["pancake_c"], ids["support"])
    assert pair(ids["tool_g0"], ids["stop"])
    assert not pair(ids["tool_g0"], ids["support"]) and not pair(ids["pancake_r0"], ids["pancake_r1"])
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ncon <= 13  # the pancake resting on its support, nothing touching the tool yet


def test_pancake_hinge_limits_are_radians():
    """The ring hinges stop at +-PANCAKE_HINGE_RANGE rad (MJCF reads angles in degrees by default,
    which once made the limit 0.8 degrees and the pancake rigid), and a ring sphere off the
    tool droops under its own weight, by about torque / stiffness."""
    import mujoco

    from sims_mjx import tool_geometry

    m = L.build_spec(tool_geometry(EXAMPLE_TOOLS["spatula"], L.NAME), np.zeros(6)).compile()
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == L.PANCAKE_N_RING
    np.testing.assert_allclose(m.jnt_range[hinges], [[-L.PANCAKE_HINGE_RANGE, L.PANCAKE_HINGE_RANGE]] * len(hinges))
    # the pancake alone, held by its centre: each ring sphere sags to torque / stiffness
    d = mujoco.MjData(m)
    free = m.joint("pancake_free")
    m.dof_damping[free.dofadr[0]:free.dofadr[0] + 6] = 1e6  # pin the centre sphere in place
    d.qpos[free.qposadr[0] + 2] += 0.05  # lift it off the support
    for _ in range(2000):
        mujoco.mj_step(m, d)
    lever = L.PANCAKE_RING_R / 2
    expect = L.PANCAKE_RING_MASS * -L.GRAVITY * lever / L.PANCAKE_HINGE_STIFFNESS  # rad, small-angle
    sag = np.abs(d.qpos[[m.jnt_qposadr[j] for j in hinges]])
    np.testing.assert_allclose(sag, expect, rtol=0.1)


@pytest.mark.skipif(os.environ.get("PTOOL_SLOW_TESTS") != "1",
                    reason="MJX lifting compile ~1-2 min; PTOOL_SLOW_TESTS=1 runs it")
def test_lifting_engines_agree_on_categories():
    V = _v("spatula", "pencil")
    c = simulate(V, "lifting_pancake", engine="mujoco", runs=1)
    j = simulate(V, "lifting_pancake", engine="mjx", runs=1)
    assert np.array_equal(c.category, j.category)


def test_lifting_run_ends_a_hold_after_its_own_lift(monkeypatch):
    """Scene v3: a run lasts the slide, the tool's own lift (faster for lighter tools) and
    HOLD_S, and simulate's C rollouts stopped there score exactly like a full ``N_STEPS``
    rollout measured on its records up to that step."""
    import sims_mjx._simulate as S
    from sims_mjx import tool_geometry
    from sims_mjx._engines import run_models

    V = _v("spatula", "pencil", "hammer")  # 0.12, 0.006, 0.5 kg
    ms = [S._compile(L, tool_geometry(v, L.NAME), np.zeros(6)) for v in V]
    steps = [S.run_steps(L, m) for m in ms]
    assert steps[1] < steps[0] < steps[2] <= L.N_STEPS
    hold = int(round(L.HOLD_S / L.TIMESTEP))
    for m, n in zip(ms, steps):
        t_end = L.slide_distance() / L.SLIDE_SPEED + L.LIFT_HEIGHT / L.lift_speed(m.body("tool").mass[0]) + L.HOLD_S
        assert 0 <= n * L.TIMESTEP - t_end < L.RECORD_EVERY * L.TIMESTEP
        u = L.controls(m)
        assert np.array_equal(u[n - hold:n], np.broadcast_to(u[n - 1], (hold, 2)))  # held still for HOLD_S
        assert not np.array_equal(u[n - hold - L.RECORD_EVERY - 1], u[n - 1])  # and not much longer
    full = run_models(ms, np.stack([L.controls(m) for m in ms]), L.N_STEPS, L.RECORD_EVERY, "mujoco")
    monkeypatch.setattr(S, "LENGTH_GROUP", 1)  # every rollout stops at its own end
    r = S.simulate(V, L.NAME, engine="mujoco", runs=1)
    for j, (m, n) in enumerate(zip(ms, steps)):
        t = n // L.RECORD_EVERY + 1
        expect = L.measure(m, full.qpos[j, :t], full.qvel[j, :t], full.sensordata[j, :t])
        assert not expect.failed and r.runs[j, 0] == expect.output, (j, r.runs[j, 0], expect)


#: A ToolWeb reference p-tool of spoon_12 (50 g) that drops the pancake off the support.
DROPPING_SPOON = np.array([0.0239, 0.0091, 0.0016, 0.1942, 1.341, 0.0, 0.0, 0.0, 0.0, 0.0016, 0.0032, 0.0479, 0.1039,
                           0.1, -0.0623, -0.2152, 0.0, 0.0, -0.0741, 0.0001, 0.0005, -0.0023, -1.5668, 3.1399, 0.0502])


def test_a_dropped_pancake_is_scored_zero_not_a_blow_up():
    """Scene v4: the scene has no floor, so a dropped pancake falls on; past 1 m that read
    as a blow-up (14 of the 1564 reference p-tools failed so). A fall is a result, scored
    0; a pancake flung a metre sideways or up still fails."""
    import sims_mjx._simulate as S
    from sims_mjx import tool_geometry
    from sims_mjx._engines import run_models

    m = S._compile(L, tool_geometry(DROPPING_SPOON, L.NAME), np.zeros(6))
    n = S.run_steps(L, m)
    tr = run_models([m], L.controls(m)[None, :n], n, L.RECORD_EVERY, "mujoco")
    z = tr.sensordata[0, :, 2]  # the centre sphere's height
    assert z.min() < z[0] - 1.0  # the case this test is about: it fell more than BLOWUP_DIST
    ms = L.measure(m, tr.qpos[0], tr.qvel[0], tr.sensordata[0])
    assert not ms.failed and ms.output == 0.0, ms
    flung = tr.sensordata[0].copy()
    flung[-1, 0::3][:L.PANCAKE_N_RING + 1] += 1.5  # every sphere 1.5 m along x at the end
    assert L.measure(m, tr.qpos[0], tr.qvel[0], flung).reason == "blow-up"
