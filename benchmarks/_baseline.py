"""Shared pieces of the fitting benchmarks: the scipy baseline and synthetic clouds.

``scipy_trf_fit`` is the analogue of the original MATLAB pipeline's ``lsqnonlin``
superellipsoid fit: one ``scipy.optimize.least_squares(method="trf")`` per cloud on
the Solina-Bajcsy cost ``sqrt(a1 a2 a3) (F^e1 - 1)`` of a plain superellipsoid
(11 parameters: a1 a2 a3, e1 e2, ZYZ Euler angles, centre) from a PCA start
(centre = mean, axes = principal axes, scales = half extents in the PCA frame,
e = (1, 1)), with scales bounded to [0.5, 2] x their start and e to [0.1, 2];
finite-difference Jacobian, as lsqnonlin's default. Residuals are vectorised numpy.

Also: random SQs of each sub-fit kind (the recipe of ``tests/conftest.py``, copied
here so the benchmarks do not import the tests) and the four cloud conditions of
the superquadric-recovery literature (clean / partial / noise / outliers).

Not a benchmark itself; imported by ``fit_accuracy.py`` and ``fit_speed.py``.
"""

from __future__ import annotations

import json
import sys
import time
from functools import lru_cache
from pathlib import Path

import numpy as np

import ptool_jax as pt

_TINY = 1e-300


def log(*a) -> None:
    """Progress/info to stderr (stdout carries only the JSON result)."""
    print(*a, file=sys.stderr, flush=True)


@lru_cache(maxsize=None)
def code_version(models: bool = True) -> str:
    """What a benchmark's cached per-tool results depend on: ptool's version, the sources of its
    four packages and (``models``) the shipped task-function models, whose thresholds set the
    categories. A cache key with it is not reused after a code change that kept the version
    number."""
    import hashlib

    from ptool_jax._aot import _source_digest

    h = hashlib.sha256(_source_digest().encode())
    for f in sorted((Path(__file__).resolve().parents[1] / "train" / "models").rglob("*.npz")) if models else []:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return f"{pt.__version__}+{h.hexdigest()[:16]}"


def ptool_workers() -> int:
    """Cores ``fit_superquadrics`` uses by default (its private ``_workers``, else the CPU affinity)."""
    import os

    f = getattr(getattr(pt, "_fit", None), "_workers", None)
    if f is not None:
        return int(f())
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


# ----------------------------------------------------------------------------- rotations (numpy)


def euler_zyz_to_matrix_np(phi: float, theta: float, psi: float) -> np.ndarray:
    """``Rz(phi) Ry(theta) Rz(psi)`` (the same convention as ``pt.euler_zyz_to_matrix``)."""
    c1, s1 = np.cos(phi), np.sin(phi)
    c2, s2 = np.cos(theta), np.sin(theta)
    c3, s3 = np.cos(psi), np.sin(psi)
    Rz1 = np.array([[c1, -s1, 0.0], [s1, c1, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[c2, 0.0, s2], [0.0, 1.0, 0.0], [-s2, 0.0, c2]])
    Rz3 = np.array([[c3, -s3, 0.0], [s3, c3, 0.0], [0.0, 0.0, 1.0]])
    return Rz1 @ Ry @ Rz3


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` -> rotation matrix."""
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


# ----------------------------------------------------------------------------- scipy baseline


def _solina_residuals(x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``sqrt(a1 a2 a3) (F^e1 - 1)`` per point for parameters ``x`` (11,), points ``P`` (N, 3)."""
    a1, a2, a3, e1, e2, phi, theta, psi, tx, ty, tz = x
    R = euler_zyz_to_matrix_np(phi, theta, psi)
    loc = (P - np.array([tx, ty, tz])) @ R  # R^T (p - t), row-wise
    # |u|^p = exp(p log|u|), computed in logs so that tiny e do not overflow
    lx = np.log(np.abs(loc[:, 0] / a1) + _TINY)
    ly = np.log(np.abs(loc[:, 1] / a2) + _TINY)
    lz = np.log(np.abs(loc[:, 2] / a3) + _TINY)
    lxy = np.logaddexp(2.0 / e2 * lx, 2.0 / e2 * ly)  # log((x/a1)^(2/e2) + (y/a2)^(2/e2))
    logF = np.logaddexp(e2 / e1 * lxy, 2.0 / e1 * lz)
    Fe1 = np.exp(np.minimum(e1 * logF, 700.0))
    return np.sqrt(a1 * a2 * a3) * (Fe1 - 1.0)


def pca_start(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PCA initial parameters (11,) and their scales (3,) for :func:`scipy_trf_fit`."""
    mu = P.mean(0)
    d = P - mu
    _, V = np.linalg.eigh(d.T @ d / len(P))
    V = V[:, ::-1].copy()  # columns: major, middle, minor axis -> local x, y, z
    if np.linalg.det(V) < 0:
        V[:, 2] *= -1.0
    q = d @ V
    half = np.maximum(0.5 * (q.max(0) - q.min(0)), 1e-9)
    centre = mu  # the literature's start: the centroid (not the box centre)
    euler = np.asarray(pt.matrix_to_euler_zyz(V), np.float64)
    x0 = np.concatenate([half, [1.0, 1.0], euler, centre])
    return x0, half


def scipy_trf_fit(points: np.ndarray, max_nfev: int | None = None) -> tuple[pt.Superquadric, dict]:
    """Fit a plain superellipsoid to ``points`` (N, 3) with scipy's trf (see module docstring).

    Returns the fitted :class:`pt.Superquadric` and info (nfev, cost, status, seconds).
    """
    from scipy.optimize import least_squares

    P = np.asarray(points, np.float64)
    t0 = time.perf_counter()
    x0, half = pca_start(P)
    lo = np.concatenate([0.5 * half, [0.1, 0.1], [-np.inf] * 3, [-np.inf] * 3])
    hi = np.concatenate([2.0 * half, [2.0, 2.0], [np.inf] * 3, [np.inf] * 3])
    res = least_squares(_solina_residuals, x0, bounds=(lo, hi), method="trf", args=(P,), max_nfev=max_nfev)
    dt = time.perf_counter() - t0
    x = res.x
    sq = pt.Superquadric.create(
        scale=x[0:3], shape=np.clip(x[3:5], 0.1, 2.0), euler_zyz=x[5:8], centre=x[8:11]
    )
    return sq, {"nfev": int(res.nfev), "cost": float(res.cost), "status": int(res.status), "seconds": dt}


# ----------------------------------------------------------------------------- synthetic shapes


#: The shape recipe shared with the tests: the library's synthetic-data generator.
random_sq = pt.random_superquadric


def emit(out: dict, path: str | None) -> dict:
    """Print ``out`` as JSON on stdout and, with ``path``, write the same text there."""
    text = json.dumps(out, indent=1)
    print(text)
    if path:
        Path(path).write_text(text + "\n")
    return out


#: Condition names (keys of the JSON) and the shared npz key prefixes.
CONDITIONS = ("a_clean", "b_partial", "c_noise", "d_outlier")
PARTIAL_KEEP = 0.6
NOISE_FRACTION = 0.05
#: The shared clouds hold 20% outliers *of the final cloud*: 0.25 N added to N surface points
#: (992 -> 1240); the generated sets follow the same recipe.
OUTLIERS_ADDED_PER_POINT = 0.25


def make_conditions(
    clean: np.ndarray, scale: np.ndarray, centre: np.ndarray, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """The four conditions of a clean full-view cloud (see ``synthetic_sq/README.md``).

    (b) the 60% of the points nearest a random surface point (a random cloud point);
    (c) uniform noise of +-5% of a1 per coordinate; (d) 0.25 N outliers (20% of the
    result) from a Gaussian around ``centre`` with sd = max scale, shuffled in.
    """
    clean = np.asarray(clean, np.float64)
    n = len(clean)
    seed = clean[rng.integers(n)]
    d = np.linalg.norm(clean - seed, axis=1)
    partial = clean[np.argsort(d)[: int(round(PARTIAL_KEEP * n))]]
    noise = clean + rng.uniform(-1.0, 1.0, clean.shape) * NOISE_FRACTION * float(scale[0])
    n_out = int(round(OUTLIERS_ADDED_PER_POINT * n))
    out = rng.normal(0.0, float(np.max(scale)), (n_out, 3)) + centre
    outl = np.concatenate([clean, out])[rng.permutation(n + n_out)]
    return {"a_clean": clean, "b_partial": partial, "c_noise": noise, "d_outlier": outl}
