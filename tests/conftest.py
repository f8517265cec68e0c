"""Shared fixtures: random SQs of every kind, and the shared data directory."""

from __future__ import annotations

import numpy as np
import pytest

import ptool_jax as pt


def random_sq(rng: np.random.Generator, kind: str) -> pt.Superquadric:
    """A random SQ of one sub-fit kind with a uniformly random rotation (metres)."""
    from scipy.spatial.transform import Rotation

    scale = rng.uniform(0.02, 0.12, 3)
    shape = rng.uniform(0.1, 1.9, 2)
    R = Rotation.random(random_state=rng).as_matrix()
    euler = np.asarray(pt.matrix_to_euler_zyz(R))
    centre = rng.uniform(-0.5, 0.5, 3)
    taper = np.zeros(2)
    bend = 0.0
    k = pt.SUPERELLIPSOID
    if kind == "tapered":
        taper = rng.uniform(-0.6, 0.6, 2)
    elif kind == "bent":
        scale[2] = rng.uniform(0.08, 0.15)
        scale[:2] = rng.uniform(0.01, 0.03, 2)
        bend = float(rng.choice([-1, 1]) * scale[2] / rng.uniform(0.3, 0.9))  # bent by 0.3-0.9 rad each way
    elif kind == "paraboloid":
        k = pt.SUPERPARABOLOID
        shape[0] = rng.uniform(0.4, 1.9)
    return pt.Superquadric.create(scale, shape, euler, centre, taper, bend, k)


@pytest.fixture(scope="session")
def data_dir():
    d = pt.find_data_dir()
    if d is None:
        pytest.skip("shared data directory not found (../shared/data or PTOOL_DATA)")
    return d
