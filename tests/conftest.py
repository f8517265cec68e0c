"""Shared fixtures: random SQs of every kind, and the shared data directory."""

from __future__ import annotations

import pytest

import ptool_jax as pt


random_sq = pt.random_superquadric  # tests draw their shapes from the library's generator


@pytest.fixture(scope="session")
def data_dir():
    d = pt.find_data_dir()
    if d is None:
        pytest.skip("shared data directory not found (../shared/data or PTOOL_DATA)")
    return d
