"""Cavity fractions: which side of a fitted surface the material is on, from outward normals."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import ptool_jax as pt

BOWL = pt.Superquadric.create(scale=(0.05, 0.04, 0.03), shape=(1.2, 0.8), euler_zyz=(0.3, 1.1, -0.4),
                              centre=(0.02, -0.01, 0.1), kind=pt.SUPERPARABOLOID)
ROD_END = pt.Superquadric.create(scale=(0.02, 0.02, 0.08), shape=(0.6, 1.0), euler_zyz=(1.0, 0.5, 0.2),
                                 taper=(0.3, -0.2), bend=2.0)


@pytest.mark.parametrize("sq", [BOWL, ROD_END], ids=["superparaboloid", "tapered-bent superellipsoid"])
def test_outward_normals_say_solid_and_flipped_ones_say_cavity(sq):
    """On an SQ's own surface sample: its outward normals agree with grad F everywhere (0), the
    flipped normals face the cavity everywhere (1), half of each gives a half, and points
    without a normal do not count."""
    s = pt.sample_surface(sq, jax.random.key(0), 600)
    P, N = np.asarray(s.points), np.asarray(s.normals)
    assert float(pt.cavity_fraction(sq, P, N)) == 0.0
    assert float(pt.cavity_fraction(sq, P, -N)) == 1.0
    half = np.where((np.arange(len(P)) % 2 == 0)[:, None], N, -N)
    assert float(pt.cavity_fraction(sq, P, half)) == pytest.approx(0.5, abs=1e-12)
    unknown = np.where((np.arange(len(P)) < 450)[:, None], 0.0, -N)  # only the last 150 have a normal
    assert float(pt.cavity_fraction(sq, P, unknown)) == 1.0
    assert np.isnan(float(pt.cavity_fraction(sq, P, np.zeros_like(N))))


def test_a_bowl_and_the_cap_of_a_solid_are_told_apart():
    """The same superparaboloid fitted to a bowl's two walls (inner wall's normals facing the
    cavity) and to a solid's convex end: only the second is a cap. A superellipsoid, and a
    cloud without normals, is never called one."""
    s = pt.sample_surface(BOWL, jax.random.key(1), 800)
    P, N = np.asarray(s.points), np.asarray(s.normals)
    inner = P - 0.002 * N  # the inner wall, 2 mm inside the outer, its outward normal into the cavity
    walls_p, walls_n = np.concatenate([P, inner]), np.concatenate([N, -N])
    sqs = pt._superquadric.stack([BOWL, BOWL, BOWL, ROD_END])
    rod = pt.sample_surface(ROD_END, jax.random.key(2), 300)
    f = pt.cavity_fractions(sqs, [walls_p, P, P[:100], np.asarray(rod.points)],
                            [walls_n, N, np.zeros((100, 3)), np.asarray(rod.normals)])
    assert f.shape == (4,) and 0.35 < f[0] < 0.65 and f[1] == 0.0 and np.isnan(f[2]) and f[3] == 0.0
    np.testing.assert_array_equal(pt.is_cap(sqs.kind, f), [False, True, False, False])
    with pytest.raises(ValueError, match="one cloud and one normals array per SQ"):
        pt.cavity_fractions(sqs, [P], [N])
