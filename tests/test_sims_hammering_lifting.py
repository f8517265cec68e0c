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


@pytest.mark.skipif(not os.environ.get("PTOOL_SLOW"), reason="MJX lifting compile ~1-2 min; PTOOL_SLOW=1 runs it")
def test_lifting_engines_agree_on_categories():
    V = _v("spatula", "pencil")
    c = simulate(V, "lifting_pancake", engine="mujoco", runs=1)
    j = simulate(V, "lifting_pancake", engine="mjx", runs=1)
    assert np.array_equal(c.category, j.category)
