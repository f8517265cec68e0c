"""Superquadric recovery accuracy on synthetic clouds: ptool vs a scipy trf baseline.

What it measures (the synthetic protocol of the superquadric-recovery literature,
e.g. EMS, Liu et al. 2022): every method fits the same clouds, in four conditions

  (a) a_clean    clean full view, ~1000 near-uniform surface points
  (b) b_partial  the 60% of (a)'s points nearest a random surface point
  (c) c_noise    (a) + uniform noise of +-5% of a1 per coordinate
  (d) d_outlier  (a) + 20% outliers (0.25 N points added, as in the shared clouds:
                 992 -> 1240) from a Gaussian around the centre with sd = max scale

on four shape sets: ``plain`` = the 50 shared superellipsoids of
``<data>/synthetic_sq/superellipsoids_4conditions.npz`` (the exact clouds on which the
anchors below were measured), and generated ``tapered``, ``bent``, ``paraboloid`` sets
(``--n`` each, uniformly random rotations, e1, e2 in [0.1, 1.9], paraboloid e1 in
[0.4, 1.9]; clean clouds are 1000 points of ``pt.sample_surface``; outliers around
the centroid of the clean cloud).

Methods: ``ptool`` (``pt.FitConfig()``), ``ptool_partial_view``
(``pt.PARTIAL_VIEW``: ``pt.FitConfig(cost="radial", extent="radius", select="points", ...)``),
``ptool_any_view`` (``pt.ANY_VIEW``: the defaults, then ``PARTIAL_VIEW`` with a second pass
against outliers and two draws for the clouds whose fit scores above its sampling floor; each cell
also counts the ``refitted`` clouds) and ``scipy_trf`` (one
``scipy.optimize.least_squares(method="trf")`` per cloud on the Solina-Bajcsy cost
of a plain superellipsoid from a PCA start, see ``_baseline.py``; on the deformed
sets it is still a plain fit and reported as such).

Score per fit: ``surface_chamfer(true, fitted) / max(true scale)`` (symmetric
surface-to-mesh Chamfer, floor ~1e-4); success = ratio < 0.02. Reported per method x
set x condition: success rate, median, 90th percentile and mean ratio, ms per fit
(ptool: wall time of one batched ``fit_superquadrics`` call over the set's clouds /
their number, on all cores, after a warm-up call so compile time is excluded; scipy:
per cloud, one core) and ptool's chosen sub-fit counts; plus the measurement floor
``surface_chamfer(gt, gt)``, the compile time and the published anchors.

Run (from the repository root)::

    .venv/bin/python benchmarks/fit_accuracy.py --out fit_accuracy.json     # full (long)
    .venv/bin/python benchmarks/fit_accuracy.py --quick                      # smoke test (~1-2 min)

The partial-view cells also count ``failures_as_good_as_truth``: failed fits whose ``D(P,S)`` to
the view is within 1.2x the true shape's (the view does not tell them apart; e.g. a piece of the
middle of a long rod, which a shorter rod fits as exactly).

Options: ``--n`` shapes per generated set (default 50), ``--sets``, ``--methods``,
``--scipy-sets`` (default all sets), ``--per-cloud`` (add every ratio to the JSON),
``--seed``. Prints one JSON object on stdout; progress goes to stderr. Sets
``OPENBLAS_NUM_THREADS=1`` (unless set): threaded OpenBLAS made scipy's small SVDs
20-50x slower on the busy 2-core machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see the docstring: threaded BLAS on tiny
os.environ.setdefault("OMP_NUM_THREADS", "1")  # SVDs is 20-50x slower on a busy 2-core machine

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from functools import lru_cache  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ptool_jax as pt  # noqa: E402
from _baseline import (  # noqa: E402
    CONDITIONS,
    emit,
    OUTLIERS_ADDED_PER_POINT,
    log,
    make_conditions,
    ptool_workers,
    quat_wxyz_to_matrix,
    random_sq,
    scipy_trf_fit,
)
from ptool_jax._metrics import surface_chamfer  # noqa: E402

SUCCESS = 0.02
SETS = ("plain", "tapered", "bent", "paraboloid")
METHODS = {
    "ptool": pt.FitConfig(),
    "ptool_partial_view": pt.PARTIAL_VIEW,
    "ptool_any_view": pt.ANY_VIEW,
    "scipy_trf": None,
}
ANCHORS = {
    "source": "shared/data/synthetic_sq/README.md: the same 50 `plain` clouds, 2-core machine, one fit per call",
    "metric": "sample-to-sample symmetric Chamfer / max scale (floor ~0.0028 median), success = ratio < 0.02",
    "EMS_Liu2022": {
        "success": {"a_clean": 1.00, "b_partial": 0.98, "c_noise": 1.00, "d_outlier": 1.00},
        "median_ratio": {"a_clean": 0.0029, "b_partial": 0.0030, "c_noise": 0.0048, "d_outlier": 0.0028},
        "ms_per_fit": {"a_clean": 28, "b_partial": 41, "c_noise": 113, "d_outlier": 88},
        "ms_per_fit_range": {"a_clean": "28-40", "b_partial": "33-41", "c_noise": "102-114", "d_outlier": "77-91"},
    },
    "scipy_trf_their_measurement": {
        "success": {"a_clean": 0.74, "b_partial": 0.56, "c_noise": 0.74, "d_outlier": 0.00},
        "median_ratio": {"a_clean": 0.0086, "b_partial": 0.0129, "c_noise": 0.0099, "d_outlier": 0.498},
        "ms_per_fit": "~30 (23-32; outliers 160-226)",
    },
}
NOTE = (
    "Our score is surface_chamfer: a surface-to-MESH symmetric Chamfer (floor ~1e-4 of the size, see "
    "'floor'), while the anchors used a sample-to-sample Chamfer (floor ~0.0028). The success threshold "
    "(0.02) is comparable; medians below ~0.003 are not (theirs cannot go below their floor). "
    "ptool ms/fit is a batched call on all cores; scipy and the anchors are one fit per call on one core."
)


def gt_plain(data: dict, i: int) -> pt.Superquadric:
    R = quat_wxyz_to_matrix(data["gt_q"][i])
    return pt.Superquadric.create(
        scale=data["gt_a"][i], shape=data["gt_e"][i], euler_zyz=np.asarray(pt.matrix_to_euler_zyz(R)), centre=data["gt_t"][i]
    )


def check_gt(sq: pt.Superquadric, cloud: np.ndarray) -> float:
    """Max |F - F_surface| of the ground truth's inside-outside function over the clean cloud
    (F_surface = 1 for a superellipsoid, 0 for a superparaboloid)."""
    F = np.asarray(jax.vmap(pt.inside_outside, (None, 0))(sq, cloud))
    return float(np.max(np.abs(F - (0.0 if int(sq.kind) == pt.SUPERPARABOLOID else 1.0))))


def build_sets(sets, n: int, n_plain: int | None, seed: int) -> tuple[dict, dict]:
    """{set: (list of gt SQs, {condition: list of clouds})} and info."""
    out, info = {}, {}
    data_dir = pt.find_data_dir()
    for s in sets:
        if s == "plain":
            path = data_dir / "synthetic_sq" / "superellipsoids_4conditions.npz" if data_dir else None
            if path is None or not path.is_file():
                info["plain"] = "skipped: shared data (synthetic_sq/superellipsoids_4conditions.npz) not found"
                log(info["plain"])
                continue
            d = dict(np.load(path))
            m = len(d["gt_a"]) if n_plain is None else min(n_plain, len(d["gt_a"]))
            gts = [gt_plain(d, i) for i in range(m)]
            errs = [check_gt(gts[i], d[f"a_clean_{i:02d}"]) for i in range(m)]
            info["plain"] = {
                "source": str(path),
                "n": m,
                "gt_check_max_abs_F_minus_surface_value": float(np.max(errs)),
                "n_points": {c: int(np.median([len(d[f"{c}_{i:02d}"]) for i in range(m)])) for c in CONDITIONS},
            }
            if np.max(errs) > 1e-6:
                log(f"WARNING: ground truth of the plain set does not pass through its clean clouds (max |F - 1| {np.max(errs):.3g})")
            out["plain"] = (gts, {c: [d[f"{c}_{i:02d}"] for i in range(m)] for c in CONDITIONS})
            continue
        rng = np.random.default_rng([seed, SETS.index(s)])
        gts, clouds = [], {c: [] for c in CONDITIONS}
        for i in range(n):
            sq = random_sq(rng, s)
            clean = np.asarray(pt.sample_surface(sq, jax.random.key(int(rng.integers(2**31))), 1000).points)
            conds = make_conditions(clean, np.asarray(sq.scale), clean.mean(0), rng)
            gts.append(sq)
            for c in CONDITIONS:
                clouds[c].append(conds[c])
        info[s] = {
            "source": f"generated (random_sq recipe, seed {seed})",
            "n": n,
            "gt_check_max_abs_F_minus_surface_value": float(max(check_gt(g, clouds["a_clean"][i]) for i, g in enumerate(gts[:5]))),
            "n_points": {c: int(np.median([len(x) for x in clouds[c]])) for c in CONDITIONS},
        }
        out[s] = (gts, clouds)
    return out, info


#: A failed fit "explains the view as well as the truth" if its D(P,S) is at most this many
#: times the true shape's (the sampling floor of D(P,S) to sample planes is ~0.002 of the size).
AS_GOOD_AS_TRUTH = 1.2


def point_distances(sq: pt.Superquadric, cloud: np.ndarray, key: int = 1, cap: float | None = None) -> np.ndarray:
    """``(N,)`` each point of ``cloud`` ``(N, 3)``'s distance to ``sq``'s surface (any kind and
    deformation): to the tangent plane of its nearest surface sample (``FitConfig().n_points``
    samples drawn with ``key``, ``ptool_jax._fit.point_distances``), capped at ``cap`` (m; None: not
    capped), metres. The per-point terms of the ``select="points"`` score (``_fit._scores``)."""
    P = np.asarray(cloud)
    d = np.asarray(_point_distances_jit()(sq, P, np.ones(len(P)), jax.random.key(key)))
    return d if cap is None else np.minimum(d, cap)


@lru_cache(maxsize=None)
def _point_distances_jit():
    """``ptool_jax._fit.point_distances``' distances, jit-compiled (a few per cloud size: eager,
    the benchmarks that score many clouds spent most of their time there)."""
    from ptool_jax import _fit

    return jax.jit(lambda sq, P, mask, key: _fit.point_distances(sq, P, mask, key, _fit.FitConfig().n_points)[0])


def view_distance(sq: pt.Superquadric, cloud: np.ndarray) -> float:
    """D(P,S) of the view ``cloud`` ``(N, 3)`` to ``sq``'s surface: the mean of
    :func:`point_distances` (the ``PARTIAL_VIEW`` selection score without its cap,
    ``_fit.SELECT_TRUNCATION``), metres."""
    return float(np.mean(point_distances(sq, cloud)))


def as_good_as_truth(gt: pt.Superquadric, fit: pt.Superquadric, cloud: np.ndarray) -> bool:
    """Whether ``fit`` explains the view ``cloud`` as well as the true shape ``gt`` does
    (:data:`AS_GOOD_AS_TRUTH`): then no fitter that sees only the points can prefer the truth
    (the 60% of a long rod's points nearest a random point are a piece of its middle, which a
    shorter rod with flat ends fits as exactly as the true one)."""
    return view_distance(fit, cloud) <= AS_GOOD_AS_TRUTH * view_distance(gt, cloud)


def ratio(gt: pt.Superquadric, fit: pt.Superquadric) -> float:
    try:
        r = surface_chamfer(gt, fit) / float(np.max(np.asarray(gt.scale)))
    except Exception as e:  # noqa: BLE001 - a broken fit counts as a failure
        log(f"  chamfer failed: {e}")
        return float("inf")
    return r if np.isfinite(r) else float("inf")


def fit_ratios(gts: list, sqs: pt.Superquadric) -> list[float]:
    """:func:`ratio` of each batched fit of ``sqs`` (leading axis = clouds) against ``gts``."""
    return [ratio(g, jax.tree.map(lambda v, i=i: v[i], sqs)) for i, g in enumerate(gts)]


def stats(ratios, ms) -> dict:
    r = np.asarray(ratios, np.float64)
    fin = r[np.isfinite(r)]
    return {
        "n": int(len(r)),
        "success_rate": float(np.mean(r < SUCCESS)),
        "median": float(np.median(r)),
        "p90": float(np.percentile(r, 90)),
        "mean": float(np.mean(fin)) if len(fin) else float("inf"),
        "n_non_finite": int(len(r) - len(fin)),
        "ms_per_fit": ms,
    }


def run_ptool(name, cfg, sets, per_cloud, seed) -> tuple[dict, dict]:
    key = jax.random.key(seed)
    res_out, timing = {}, {}
    for s, (gts, clouds) in sets.items():
        res_out[s] = {}
        for c in CONDITIONS:
            cl = clouds[c]
            # warm-up on the same clouds (the first one compiles this config and block size)
            t0 = time.perf_counter()
            jax.block_until_ready(pt.fit_superquadrics(cl, key, cfg))
            warm = time.perf_counter() - t0
            t0 = time.perf_counter()
            res, refitted = jax.block_until_ready(pt.fit_superquadrics(cl, key, cfg, return_refitted=True))
            wall = time.perf_counter() - t0
            if "compile_s" not in timing:
                timing.update(first_call_s=warm, first_call_clouds=len(cl), compile_s=warm - wall,
                              note="compile_s = first (warm-up) call minus the timed second call on the same clouds")
            r = fit_ratios(gts, res.sq)
            st = stats(r, 1000.0 * wall / len(cl))
            st["wall_s"] = wall
            sub = np.asarray(res.subfit)
            st["subfit_counts"] = {k: int(np.sum(sub == j)) for j, k in enumerate(pt.SUBFITS)}
            st["median_fit_score_over_max_scale"] = float(
                np.median(np.asarray(res.fit_score) / np.array([float(np.max(np.asarray(g.scale))) for g in gts]))
            )
            if isinstance(cfg, pt.Fallback):  # how many were refitted
                st["refitted"] = int(np.sum(refitted))
            if c == "b_partial":
                fails = [i for i in range(len(cl)) if not r[i] < SUCCESS]
                st["failures_as_good_as_truth"] = sum(
                    as_good_as_truth(gts[i], jax.tree.map(lambda v, i=i: v[i], res.sq), cl[i]) for i in fails)
            if per_cloud:
                st["ratios"] = [round(x, 6) for x in r]
            res_out[s][c] = st
            log(f"{name:18s} {s:10s} {c:10s} success {st['success_rate']:.2f} median {st['median']:.4f} "
                f"p90 {st['p90']:.4f} {st['ms_per_fit']:.1f} ms/fit  {st['subfit_counts']}")
    return res_out, timing


def run_scipy(sets, scipy_sets, per_cloud) -> dict:
    out = {}
    # warm-up (first least_squares call imports and sets up; ~0.25 s)
    first = next(iter(sets.values()))[1]["a_clean"][0]
    scipy_trf_fit(first)
    for s, (gts, clouds) in sets.items():
        if s not in scipy_sets:
            continue
        out[s] = {"note": "plain superellipsoid fit" + ("" if s == "plain" else f" (cannot represent {s} shapes)")}
        for c in CONDITIONS:
            r, ms, nfev = [], [], []
            for i, cl in enumerate(clouds[c]):
                try:
                    fit, info = scipy_trf_fit(cl)
                    ms.append(1000.0 * info["seconds"])
                    nfev.append(info["nfev"])
                    r.append(ratio(gts[i], fit))
                except Exception as e:  # noqa: BLE001
                    log(f"  scipy fit failed on {s}/{c}/{i}: {e}")
                    r.append(float("inf"))
            st = stats(r, float(np.mean(ms)) if ms else None)
            st["median_ms_per_fit"] = float(np.median(ms)) if ms else None
            st["median_nfev"] = float(np.median(nfev)) if nfev else None
            if per_cloud:
                st["ratios"] = [round(x, 6) for x in r]
            out[s][c] = st
            log(f"{'scipy_trf':18s} {s:10s} {c:10s} success {st['success_rate']:.2f} median {st['median']:.4f} "
                f"p90 {st['p90']:.4f} {st['ms_per_fit']:.1f} ms/fit")
    return out


def finite_or_none(x):
    """JSON-safe copy: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny smoke run: 2 shapes per set")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--n", type=int, default=50, help="shapes per generated set (default 50)")
    ap.add_argument("--n-plain", type=int, default=None, help="use only the first N shared clouds")
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--scipy-sets", default=",".join(SETS), help="sets the scipy baseline runs on")
    ap.add_argument("--floor-n", type=int, default=5, help="shapes per set for the measurement floor")
    ap.add_argument("--per-cloud", action="store_true", help="include every ratio in the JSON")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.quick:
        a.n, a.n_plain, a.floor_n = 2, 2, 1
    sets_req = [s for s in a.sets.split(",") if s]
    methods = [m for m in a.methods.split(",") if m]
    for m in methods:
        if m not in METHODS:
            ap.error(f"unknown method {m!r} (choose from {list(METHODS)})")

    t_start = time.perf_counter()
    sets, set_info = build_sets(sets_req, a.n, a.n_plain, a.seed)
    floor = {}
    for s, (gts, _) in sets.items():
        f = [surface_chamfer(g, g) / float(np.max(np.asarray(g.scale))) for g in gts[: a.floor_n]]
        floor[s] = {"median_ratio": float(np.median(f)), "max_ratio": float(np.max(f)), "n": len(f)}
    log(f"floor (surface_chamfer(gt, gt) / max scale): {floor}")

    results, timing = {}, {}
    for m in methods:
        if METHODS[m] is None:
            results[m] = run_scipy(sets, [s for s in a.scipy_sets.split(",") if s], a.per_cloud)
        else:
            results[m], timing[m] = run_ptool(m, METHODS[m], sets, a.per_cloud, a.seed)

    summary = {
        m: {s: {c: [round(v["success_rate"], 3), round(v["median"], 5), round(v["p90"], 5),
                    None if v["ms_per_fit"] is None else round(v["ms_per_fit"], 1)]
                for c, v in sd.items() if c in CONDITIONS}
            for s, sd in md.items()}
        for m, md in results.items()
    }
    out = {
        "benchmark": "fit_accuracy",
        "quick": a.quick,
        "metric": "surface_chamfer(true, fitted) / max(true scale); success = ratio < 0.02",
        "note": NOTE,
        "summary_format": "method -> set -> condition -> [success_rate, median, p90, ms_per_fit]",
        "summary": summary,
        "anchors": ANCHORS,
        "floor": floor,
        "ptool_timing": timing,
        "sets": set_info,
        "conditions": {
            "a_clean": "~1000 near-uniform surface points",
            "b_partial": "60% of (a) nearest a random surface point",
            "c_noise": "(a) + U(-0.05 a1, 0.05 a1) per coordinate",
            "d_outlier": f"(a) + {OUTLIERS_ADDED_PER_POINT} N Gaussian outliers (20% of the result), sd = max scale",
        },
        "methods": {
            "ptool": "pt.FitConfig() (all four sub-fits)",
            "ptool_partial_view": "pt.PARTIAL_VIEW = " + repr(pt.PARTIAL_VIEW),
            "ptool_any_view": "pt.ANY_VIEW: the defaults, then pt.PARTIAL_VIEW with refit_beyond="
                              f"{pt.ANY_VIEW.then.refit_beyond:g} (a second pass against outliers) and draws="
                              f"{pt.ANY_VIEW.then.draws} (the solver run on that many subsets) for the clouds "
                              f"whose default fit scores above {pt.ANY_VIEW.above} times its sampling floor",
            "scipy_trf": "scipy least_squares trf, Solina-Bajcsy cost, plain superellipsoid, PCA start (benchmarks/_baseline.py)",
        },
        "results": results,
        "environment": {
            "cpu_cores_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
            "ptool_workers": ptool_workers(),
            "jax": jax.__version__,
            "jax_backend": jax.default_backend(),
            "python": platform.python_version(),
            "machine": platform.machine(),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        },
        "total_s": time.perf_counter() - t_start,
    }
    out = finite_or_none(out)  # null = non-finite (e.g. a p90 over failed fits)
    return emit(out, a.out)


if __name__ == "__main__":
    main()
