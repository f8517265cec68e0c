"""Random superquadrics for tests, benchmarks and experiments (synthetic data)."""

from __future__ import annotations

import numpy as np

from ._rotation import matrix_to_euler_zyz
from ._superquadric import SUPERELLIPSOID, SUPERPARABOLOID, Superquadric

__all__ = ["SYNTHETIC_KINDS", "random_superquadric"]

#: The kinds :func:`random_superquadric` draws, named like the fitter's sub-fits.
SYNTHETIC_KINDS = ("plain", "tapered", "bent", "paraboloid")


def random_superquadric(rng: np.random.Generator, kind: str = "plain") -> Superquadric:
    """A random SQ of one sub-fit kind, uniformly randomly rotated, centred in [-0.5, 0.5]^3 m.

    Scales U(0.02, 0.12) m; e1, e2 U(0.1, 1.9). ``"tapered"``: Kx, Ky U(-0.6, 0.6).
    ``"bent"``: long and thin (a3 U(0.08, 0.15) m, a1, a2 U(0.01, 0.03) m), bent by
    0.3-0.9 rad each way from the centre. ``"paraboloid"``: a superparaboloid, e1 U(0.4, 1.9).
    """
    from scipy.spatial.transform import Rotation

    if kind not in SYNTHETIC_KINDS:
        raise ValueError(f"unknown kind {kind!r}; expected one of {SYNTHETIC_KINDS}")
    scale = rng.uniform(0.02, 0.12, 3)
    shape = rng.uniform(0.1, 1.9, 2)
    euler = np.asarray(matrix_to_euler_zyz(Rotation.random(random_state=rng).as_matrix()))
    centre = rng.uniform(-0.5, 0.5, 3)
    taper, bend, k = np.zeros(2), 0.0, SUPERELLIPSOID
    if kind == "tapered":
        taper = rng.uniform(-0.6, 0.6, 2)
    elif kind == "bent":
        scale[2] = rng.uniform(0.08, 0.15)
        scale[:2] = rng.uniform(0.01, 0.03, 2)
        bend = float(rng.choice([-1, 1]) * scale[2] / rng.uniform(0.3, 0.9))
    elif kind == "paraboloid":
        k = SUPERPARABOLOID
        shape[0] = rng.uniform(0.4, 1.9)
    return Superquadric.create(scale, shape, euler, centre, taper, bend, k)
