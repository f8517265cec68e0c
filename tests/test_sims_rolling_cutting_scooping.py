"""Physics sense of rolling_dough, cutting_lasagna and scooping_grains with the example tools.

MuJoCo C runs the full schedules. MJX on CPU costs ~50 s of compile and ~10-100
env-steps/s on these many-body scenes, far beyond the CI budget: CI only checks that
MJX accepts each model (``put_model``); the MJX-vs-C comparison on a shortened schedule
runs when ``PTOOL_SLOW_TESTS=1``.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from sims_mjx._engines import run_models
from sims_mjx._geometry import tool_geometry
from sims_mjx._simulate import simulate
from sims_mjx.examples import EXAMPLE_TOOLS
from sims_mjx.tasks import cutting_lasagna, get_task, rolling_dough, scooping_grains

TASKS = ("rolling_dough", "cutting_lasagna", "scooping_grains")
SLOW = os.environ.get("PTOOL_SLOW_TESTS") == "1"


def _model(task: str, tool: str, perturbation=None) -> mujoco.MjModel:
    mod = get_task(task)
    return mod.build_spec(tool_geometry(EXAMPLE_TOOLS[tool], task), perturbation).compile()


@pytest.fixture(scope="module")
def outputs() -> dict[tuple[str, str], float]:
    """Nominal (1-run) C outputs of the example tools the physics tests compare."""
    cases = {
        "rolling_dough": ("rolling_pin", "bottle", "fork"),
        "cutting_lasagna": ("knife", "bottle"),
        "scooping_grains": ("bowl", "ladle", "knife", "bottle", "hammer"),
    }
    out = {}
    for task, names in cases.items():
        res = simulate(np.stack([EXAMPLE_TOOLS[n] for n in names]), task, engine="mujoco", runs=1, seed=0)
        assert not res.failed.any(), (task, res.reasons)
        for n, o in zip(names, res.output):
            out[task, n] = float(o)
    return out


# ----------------------------------------------------------------------------- physics


def test_rolling_pin_and_bottle_flatten_more_than_fork(outputs):
    pin, bottle, fork = (outputs["rolling_dough", n] for n in ("rolling_pin", "bottle", "fork"))
    # Scene v2 (a converged solver): the fork's flat head, spun at 15 rad/s under the
    # 100 N push, flattens most elements it sweeps (6.5) and the bottle only a little more
    # (6.9). Scene v1 had the fork at 4.0 by an unconverged solve that gave it anything
    # from 0 to 8 under 2 mm of pose jitter; this test then asked for a margin of 1.
    assert pin > fork + 2.0 and bottle > fork, (pin, bottle, fork)
    assert pin >= 9.0  # a 40 cm rolling pin flattens the whole 15 cm grid


def test_knife_cuts_better_than_bottle(outputs):
    knife, bottle = outputs["cutting_lasagna", "knife"], outputs["cutting_lasagna", "bottle"]
    assert knife > 0.9 and bottle < 0.3, (knife, bottle)


def test_bowl_or_ladle_scoops_more_than_knife(outputs):
    bowl, ladle, knife = (outputs["scooping_grains", n] for n in ("bowl", "ladle", "knife"))
    assert max(bowl, ladle) >= knife + 2, (bowl, ladle, knife)
    assert bowl >= 3  # a 14 cm bowl holds several 29 mm grains


def test_grains_on_a_convex_head_are_not_scooped(outputs):
    # a bottle or a hammer head can carry grains on its top, but holds none in a cavity
    assert outputs["scooping_grains", "bottle"] == 0 and outputs["scooping_grains", "hammer"] == 0
    assert outputs["scooping_grains", "bowl"] > outputs["scooping_grains", "bottle"]


def test_categories_order(outputs):
    """The calibrated (or provisional) thresholds put the good tool in a higher category."""
    from sims_mjx._calibration import thresholds
    from sims_mjx._simulate import categorize

    for task, good, bad in (("rolling_dough", "rolling_pin", "fork"), ("cutting_lasagna", "knife", "bottle"),
                            ("scooping_grains", "bowl", "knife")):
        th = thresholds(task)
        cg, cb = categorize(np.array([outputs[task, good], outputs[task, bad]]), th)
        assert cg > cb, (task, outputs[task, good], outputs[task, bad])


def test_grain_pile_starts_at_rest_and_sleeps():
    """Scene v3: the settled pile is at rest when a run begins, so MuJoCo C puts it to sleep
    until the tool arrives (v2's pile had 69 grains above 1 cm/s at step 0, and never slept)."""
    m = _model("scooping_grains", "bowl")
    d = mujoco.MjData(m)
    u = scooping_grains.controls(m)
    for k in range(40):  # 0.2 s; the bowl reaches the pile after ~0.7 s
        d.ctrl[:] = u[k]
        mujoco.mj_step(m, d)
    v = d.qvel[[m.joint(f"grain_{k}").dofadr[0] for k in range(scooping_grains.N_GRAINS)]]
    assert np.abs(v).max() < scooping_grains.SETTLED_SPEED
    assert d.ntree_awake == 1  # only the tool's tree (elbow + tool) is simulated


@pytest.mark.parametrize("task, tool, tol", [("rolling_dough", "fork", 1e-2), ("cutting_lasagna", "knife", 1e-4)])
def test_sleeping_elements_leave_the_score_unchanged(task, tool, tol):
    """Rolling v3 / cutting v2: MuJoCo C freezes the dough elements or lasagne columns the
    tool is not touching (each is its own tree), and wakes them on contact: the score is
    the one with sleeping off (fork 6.516 both; knife to 2e-7)."""
    mod = get_task(task)
    models = []
    for sleep in (True, False):
        spec = mod.build_spec(tool_geometry(EXAMPLE_TOOLS[tool], task), None)
        if not sleep:
            spec.option.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        models.append(spec.compile())
    on, off = (mod.measure(m, *(x[0] for x in run_models([m], mod.controls(m)[None], mod.N_STEPS,
                                                          mod.RECORD_EVERY, "mujoco")))
               for m in models)
    assert not on.failed and not off.failed and abs(on.output - off.output) < tol, (on, off)
    m = models[0]
    d = mujoco.MjData(m)
    u = mod.controls(m)
    for k in range(51):
        d.ctrl[:] = u[k]
        mujoco.mj_step(m, d)
    assert m.ntree == mod.GRID**2 + 1 and d.ntree_awake < 0.1 * m.ntree  # the tool has touched none yet


def test_spilled_grain_comes_to_rest():
    """A grain flicked out of the box onto the frictionless ground stops (the grains' drag)
    instead of sliding on at 1 m/s until the run reads as a blow-up (scene v2)."""
    m = _model("scooping_grains", "bowl")
    d = mujoco.MjData(m)
    j = m.joint("grain_0")
    x0 = 0.3
    d.qpos[j.qposadr[0]:j.qposadr[0] + 3] = [x0, 0.0, scooping_grains.GRAIN_RADIUS - scooping_grains.BOX_WALL_THICKNESS]
    d.qvel[j.dofadr[0]] = 1.0  # m/s along +x
    for _ in range(int(round(2.0 / m.opt.timestep))):  # 2 s, tool held up (target 0)
        mujoco.mj_step(m, d)
    tau = scooping_grains.GRAIN_MASS / scooping_grains.GRAIN_DAMPING
    assert abs(d.qvel[j.dofadr[0]]) < 0.1
    assert x0 < d.qpos[j.qposadr[0]] < x0 + 1.0 * tau + 0.01  # at most v0 * tau further


#: A 1.1 g ToolWeb reference p-tool (a 15 cm stick with an 8 mm superparaboloid cup).
TINY_SPOON = np.array([0.0039, 0.004, 0.0767, 0.1369, 1.0762, 0.0, 0.0, 0.0, 0.0, 0.0041, 0.0091, 0.0046, 0.1, 1.0,
                       0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0884, -0.0001, -3.1412, -1.5708, 0.0011])


@pytest.mark.parametrize("armature", [None, 0.0])
def test_light_tools_do_not_blow_up(monkeypatch, armature):
    """The elbow's armature (a held tool moves with the arm, not like a free 1 g body) keeps
    a 1.1 g tool's contacts with the grains stable at the 5 ms step; without it the same run
    flings grains (a blow-up), while the elbow itself tracks its ramp either way."""
    if armature is not None:
        monkeypatch.setattr(scooping_grains, "ELBOW_ARMATURE", armature)
    m = scooping_grains.build_spec(tool_geometry(TINY_SPOON, "scooping_grains")).compile()
    u = scooping_grains.controls(m)
    tr = run_models([m], u[None], scooping_grains.N_STEPS, 1, "mujoco")
    angle = tr.qpos[0, -len(u):, m.joint("elbow").qposadr[0]]  # the frames after each step
    assert np.abs(angle - u[:, 0]).max() < 0.05  # rad; the ramp's lag is kv / kp * 1 rad/s = 0.033
    every = slice(None, None, scooping_grains.RECORD_EVERY)  # the frames a simulation records
    ms = scooping_grains.measure(m, tr.qpos[0, every], tr.qvel[0, every], tr.sensordata[0, every])
    if armature is None:
        assert not ms.failed, ms.reason
    else:
        assert ms.failed and ms.reason == "blow-up"


#: The ToolWeb reference p-tool of plate_1 (one 45 x 45 x 3 cm superparaboloid, 246 g).
PLATE = np.array([0.223, 0.2235, 0.0167, 0.1, 1.0, 0.0, 0.0, 0.0, -1.0, 0.223, 0.2235, 0.0167, 0.1, 1.0,
                  0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2462])


def test_a_plate_rolling_away_like_a_wheel_is_scored_not_a_blow_up():
    """Spun about its diameter, a plate rolls off on its rim, well past the dough and 3 m
    within the run, at a few m/s: a result (it flattens little), not a blow-up (scene v4;
    until v3 a 3 m travel limit failed 55 of the 1564 reference p-tools this way)."""
    m = rolling_dough.build_spec(tool_geometry(PLATE, "rolling_dough")).compile()
    every = rolling_dough.RECORD_EVERY
    tr = run_models([m], rolling_dough.controls(m)[None], rolling_dough.N_STEPS, every, "mujoco")
    j = m.joint(rolling_dough._TOOL_JOINT)
    pa, va = j.qposadr[0], j.dofadr[0]
    travel = np.linalg.norm(tr.qpos[0, :, pa:pa + 3] - tr.qpos[0, 0, pa:pa + 3], axis=1)
    speed = np.linalg.norm(tr.qvel[0, :, va:va + 3], axis=1)
    assert travel.max() > 3.0 and speed.max() < 10.0  # the case this test is about
    ms = rolling_dough.measure(m, tr.qpos[0], tr.qvel[0], tr.sensordata[0])
    assert not ms.failed, ms.reason
    assert 0.0 <= ms.output < rolling_dough.THRESHOLDS[0]
    r = simulate(PLATE[None], "rolling_dough", engine="mujoco", runs=3)
    assert not r.failed[0] and r.category[0] >= 1


# ----------------------------------------------------------------------------- structure


@pytest.mark.parametrize("task", TASKS)
def test_signature_does_not_depend_on_tool(task):
    a, b = _model(task, "knife"), _model(task, "bowl", np.array([0.002, -0.001, 0.001, 0.01, -0.02, 0.01]))
    for f in ("nq", "nv", "nu", "ngeom", "nbody", "nsensordata", "njnt"):
        assert getattr(a, f) == getattr(b, f), f
    np.testing.assert_array_equal(a.geom_type, b.geom_type)
    np.testing.assert_array_equal(a.geom_contype, b.geom_contype)
    np.testing.assert_array_equal(a.geom_conaffinity, b.geom_conaffinity)
    assert a.signature == b.signature


@pytest.mark.parametrize("task", TASKS)
def test_module_contract(task):
    mod = get_task(task)
    assert mod.NAME == task and mod.N_STEPS % mod.RECORD_EVERY == 0
    assert list(mod.THRESHOLDS) == sorted(mod.THRESHOLDS) and len(mod.THRESHOLDS) == 3
    m = _model(task, "pencil")
    u = mod.controls(m)
    assert u.shape == (mod.N_STEPS, m.nu) and np.isfinite(u).all()
    assert m.opt.timestep == mod.TIMESTEP
    with pytest.raises(ValueError, match="geoms"):
        mod.build_spec(tool_geometry(EXAMPLE_TOOLS["pencil"], task, mod.N_TOOL_GEOMS + 4))


@pytest.mark.parametrize("task", TASKS)
def test_mjx_accepts_model(task):
    from mujoco import mjx

    mjx.put_model(_model(task, "knife"), impl="jax")


def test_contact_filtering():
    """Only tool<->object (and object<->support) pairs can collide: no object<->object pairs in
    dough or lasagne, grains against grains, box and tool but the tool never against the box."""

    def can(m, g1, g2):
        return bool((m.geom_contype[g1] & m.geom_conaffinity[g2]) or (m.geom_contype[g2] & m.geom_conaffinity[g1]))

    for task in ("rolling_dough", "cutting_lasagna"):
        m = _model(task, "knife")
        obj = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith(("dough_", "col_"))]
        assert not can(m, obj[0], obj[1])
    m = _model("scooping_grains", "bowl")
    grain = m.body("grain_0").geomadr[0]
    tool = m.geom("tool_g1").id
    floor = m.geom("box_floor").id
    assert can(m, grain, m.body("grain_1").geomadr[0]) and can(m, grain, floor) and can(m, grain, tool)
    assert not can(m, tool, floor)


# ----------------------------------------------------------------------------- measurements


def _still(m: mujoco.MjModel, T: int):
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    s = np.tile(d.sensordata, (T, 1))
    if m.nsensordata:  # a running clock
        for i in range(m.nsensor):
            if m.sensor_type[i] == mujoco.mjtSensor.mjSENS_CLOCK:
                s[:, m.sensor_adr[i]] = np.arange(T) * m.opt.timestep
    return np.tile(d.qpos, (T, 1)), np.tile(d.qvel, (T, 1)), s


@pytest.mark.parametrize("task", TASKS)
def test_failures_are_flagged(task):
    mod = get_task(task)
    m = _model(task, "knife")
    qp, qv, sd = _still(m, 5)
    still = mod.measure(m, qp, qv, sd)
    assert still.failed and still.reason == "no contact" and np.isnan(still.output)
    bad = qp.copy()
    bad[3, 0] = np.nan
    assert mod.measure(m, bad, qv, sd).reason == "nan"
    far = qp.copy()
    far[-1, :] += 10.0  # everything 10 m away
    assert mod.measure(m, far, qv, sd).failed


@pytest.mark.parametrize("task", TASKS)
def test_every_step_records_are_not_a_reset(task):
    """A run recorded after every step reads clock 0 twice (the initial state, then the first
    step's sensors, computed before time advances): not an auto-reset. A clock that goes
    back, or stalls later, is one."""
    mod = get_task(task)
    m = _model(task, "bowl")
    n = 30
    tr = run_models([m], mod.controls(m)[None, :n], n, 1, "mujoco")
    clock = tr.sensordata[0, :, m.sensor("clock").adr[0]]
    assert clock[0] == clock[1] == 0.0
    assert mod.measure(m, tr.qpos[0], tr.qvel[0], tr.sensordata[0]).reason != "nan"
    for k in (5, 1):  # the clock back to 0 at record 5 / stalled at record 2
        sd = tr.sensordata[0].copy()
        sd[k + 1:, m.sensor("clock").adr[0]] = sd[k, m.sensor("clock").adr[0]] if k == 1 else 0.0
        assert mod.measure(m, tr.qpos[0], tr.qvel[0], sd).reason == "nan"


def test_scores_on_known_states():
    h0 = rolling_dough.initial_heights().ravel()
    assert rolling_dough.score(np.zeros_like(h0)) == 10.0
    assert 1.0 < rolling_dough.score(h0) < 3.5  # untouched dough
    assert cutting_lasagna.score(np.zeros(100)) == 1.0
    assert cutting_lasagna.score(np.full(100, 0.2)) == 0.0
    assert 0.0 <= cutting_lasagna.score(np.r_[np.full(20, 0.006), np.zeros(80)]) <= 1.0
    g = scooping_grains.settled_grains()
    assert g.shape == (scooping_grains.N_GRAINS, 3)
    assert g[:, 2].min() > 0.9 * scooping_grains.GRAIN_RADIUS  # resting on the floor, inside the box
    assert np.abs(g[:, :2]).max() < scooping_grains.BOX_INNER / 2


# ----------------------------------------------------------------------------- engines


@pytest.mark.skipif(not SLOW, reason="MJX on these scenes takes minutes on CPU; set PTOOL_SLOW_TESTS=1")
@pytest.mark.parametrize("task,tools,n_steps", [("rolling_dough", ("rolling_pin", "fork"), 100),
                                                ("cutting_lasagna", ("knife", "bottle"), 200),
                                                ("scooping_grains", ("bowl", "knife"), 200)])  # 1 s at 5 ms: in the pile
def test_mjx_matches_mujoco_on_short_schedule(task, tools, n_steps):
    """Shortened schedule (contact has begun): MJX and C states agree to a few mm.

    The grain pile is compared as a pile: 100 loose spheres in contact are chaotic, so
    single grains drift apart between engines (measured: 12.7 mm at most after 200 steps, 21
    of the 1800 recorded grain-centre coordinates beyond 5 mm) while the tool, the pile's
    centroid (to 1 mm) and nearly all grains agree to a few mm."""
    mod = get_task(task)
    models = [_model(task, t) for t in tools]
    u = np.stack([mod.controls(m)[:n_steps] for m in models])
    c = run_models(models, u, n_steps, n_steps // 2, "mujoco")
    j = run_models(models, u, n_steps, n_steps // 2, "mjx")
    assert np.isfinite(j.qpos).all()
    if task != "scooping_grains":
        np.testing.assert_allclose(j.qpos, c.qpos, atol=5e-3)
        return
    m = models[0]
    grains = np.array([m.joint(f"grain_{k}").qposadr[0] for k in range(scooping_grains.N_GRAINS)])
    xyz = grains[:, None] + np.arange(3)  # (N, 3) qpos indices of the grain centres
    tool = np.setdiff1d(np.arange(m.nq), grains[:, None] + np.arange(7))
    np.testing.assert_allclose(j.qpos[..., tool], c.qpos[..., tool], atol=5e-3)
    dj, dc = j.qpos[..., xyz], c.qpos[..., xyz]  # (models, records, N, 3)
    np.testing.assert_allclose(dj.mean(axis=-2), dc.mean(axis=-2), atol=1e-3)  # the pile's centroid
    err = np.abs(dj - dc)
    assert np.mean(err < 5e-3) >= 0.97 and err.max() < 2e-2, (np.mean(err < 5e-3), err.max())
