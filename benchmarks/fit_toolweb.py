"""Fit quality and throughput on the real tool segments of ToolWeb (116 segmented meshes).

What it measures: every segment (>= ``--min-points`` points, default 20) of the 116
ToolWeb meshes in ``<data>/toolweb/meshes`` (vertex ``segm`` ids, ``pt.load_segments``)
is fitted by ONE ``pt.fit_superquadrics`` call (default ``pt.FitConfig()``,
progress bar on stderr). Reported: the number of segments (and any skipped as
degenerate), load time, the fit call's wall time and segments/s (after a warm-up
call on the first 64 segments that compiles the block size the full call uses;
``--no-warmup`` times the compile too), the distribution (median, p10, p90, max) of
the fit score ``D(P,S) + D(S,P)`` relative to the segment size (half the diagonal of
its axis-aligned bounding box), the fraction with relative score < 0.05 and < 0.1,
the chosen sub-fit counts, the median per tool category and the 10 worst segments
(file, segment id, number of points, relative score). For reading those numbers it
also reports the score's sampling floor: the relative score of a perfect fit (two
independent samples of the fitted SQ at the segment's point count), typically 0.03-0.06.

Prints ``{"skipped": "..."}`` if the shared data directory (``../shared/data`` or
``$PTOOL_DATA``) or ``toolweb/meshes`` is absent.

Run (from the repository root)::

    .venv/bin/python benchmarks/fit_toolweb.py --out fit_toolweb.json   # all 116 meshes
    .venv/bin/python benchmarks/fit_toolweb.py --quick                   # 4 meshes, smoke test

Prints one JSON object on stdout; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from collections import Counter
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import ptool_jax as pt

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit, log, ptool_workers  # noqa: E402


def score_floor(sqs: pt.Superquadric, n_valid: np.ndarray, n_points: int, seed: int, chunk: int = 64) -> np.ndarray:
    """The fit score a perfect fit would get: ``D(P,S) + D(S,P)`` between ``min(n_i, n_points)``
    points sampled on each fitted SQ (as P) and an independent ``n_points`` sample (as S),
    i.e. the sampling floor of the score at each segment's point count (m)."""

    def one(sq, k, n):
        k1, k2 = jax.random.split(k)
        P = pt.sample_surface(sq, k1, n_points).points
        S = pt.sample_surface(sq, k2, n_points).points
        mask = (jnp.arange(n_points) < n).astype(P.dtype)
        return pt.symmetric_distance(P, mask, S)

    f = jax.jit(jax.vmap(one))
    B = len(n_valid)
    keys = jax.random.split(jax.random.key(seed + 1), B)
    nv = np.minimum(n_valid, n_points)
    out = []
    for i in range(0, B, chunk):
        sl = slice(i, min(i + chunk, B))
        m = sl.stop - sl.start
        pad = chunk - m  # fixed chunk shape: one compilation
        sq = jax.tree.map(lambda v: jnp.concatenate([v[sl], jnp.repeat(v[sl][:1], pad, 0)]), sqs)
        kk = jnp.concatenate([keys[sl], jnp.repeat(keys[sl][:1], pad, 0)])
        n = jnp.asarray(np.concatenate([nv[sl], np.repeat(nv[sl][:1], pad)]))
        out.append(np.asarray(f(sq, kk, n))[:m])
    return np.concatenate(out)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run on 4 meshes spread over the set")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--max-files", type=int, default=None, help="use this many meshes (spread over the sorted list)")
    ap.add_argument("--min-points", type=int, default=20)
    ap.add_argument("--no-warmup", action="store_true", help="time the compile as part of the fit call")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--multistart", action="store_true", help="fit with FitConfig(multistart=True)")
    a = ap.parse_args(argv)
    if a.quick and a.max_files is None:
        a.max_files = 4

    data = pt.find_data_dir()
    mesh_dir = data / "toolweb" / "meshes" if data else None
    if mesh_dir is None or not mesh_dir.is_dir():
        return emit({"benchmark": "fit_toolweb", "skipped": "shared data not found (toolweb/meshes under "
                     "../shared/data or $PTOOL_DATA)"}, a.out)
    files = sorted(mesh_dir.glob("*.ply"))
    n_files_all = len(files)
    if a.max_files is not None and a.max_files < len(files):
        idx = np.unique(np.linspace(0, len(files) - 1, a.max_files).round().astype(int))
        files = [files[i] for i in idx]
    if not files:
        return emit({"benchmark": "fit_toolweb", "skipped": f"no .ply files in {mesh_dir}"}, a.out)

    t0 = time.perf_counter()
    segs, skipped, warns = [], [], Counter()
    for f in files:
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            parts = pt.load_segments(f)
        for x in w:
            warns[type(x.message).__name__] += 1
        for sid, pts, _ in parts:
            if len(pts) < a.min_points:
                skipped.append({"file": f.name, "segment": sid, "n_points": len(pts), "why": f"< {a.min_points} points"})
                continue
            try:
                pts = pt.validate_points(pts, min_points=a.min_points)
            except pt.CloudError as e:
                skipped.append({"file": f.name, "segment": sid, "n_points": len(pts), "why": str(e)})
                continue
            lo, hi = pts.min(0), pts.max(0)
            segs.append({"file": f.name, "segment": sid, "points": pts, "size": 0.5 * float(np.linalg.norm(hi - lo))})
    load_s = time.perf_counter() - t0
    log(f"{len(files)} meshes, {len(segs)} segments to fit, {len(skipped)} skipped, loaded in {load_s:.1f} s")
    if not segs:
        return emit({"benchmark": "fit_toolweb", "skipped": "no segment with enough points"}, a.out)

    cfg = pt.FitConfig(multistart=a.multistart)
    clouds = [s["points"] for s in segs]
    key = jax.random.key(a.seed)
    warm_s = None
    if not a.no_warmup:
        k = min(len(clouds), 32 * ptool_workers())  # the full call's block size (see fit_superquadrics)
        t0 = time.perf_counter()
        jax.block_until_ready(pt.fit_superquadrics(clouds[:k], key, cfg))
        warm_s = time.perf_counter() - t0
        log(f"warm-up on {k} segments: {warm_s:.1f} s")
    t0 = time.perf_counter()
    res = jax.block_until_ready(pt.fit_superquadrics(clouds, key, cfg, progress=True))
    fit_s = time.perf_counter() - t0

    score = np.asarray(res.fit_score)
    size = np.array([s["size"] for s in segs])
    rel = score / size
    npts = np.array([len(s["points"]) for s in segs])
    t0 = time.perf_counter()
    floor_rel = score_floor(res.sq, npts, cfg.n_points, a.seed, chunk=min(64, len(segs))) / size
    log(f"score floor computed in {time.perf_counter() - t0:.1f} s")
    sub = np.asarray(res.subfit)
    order = np.argsort(-rel)
    worst = [{"file": segs[i]["file"], "segment": segs[i]["segment"], "n_points": len(segs[i]["points"]),
              "relative_score": float(rel[i]), "fit_score_m": float(score[i]), "size_m": float(size[i]),
              "score_floor_relative": float(floor_rel[i]), "subfit": pt.SUBFITS[int(sub[i])]} for i in order[:10]]
    cats = Counter(s["file"].split("_")[0].lower() for s in segs)
    by_cat = {c: {"n": n, "median_relative_score": float(np.median(rel[[s["file"].split("_")[0].lower() == c for s in segs]]))}
              for c, n in sorted(cats.items())}
    out = {
        "benchmark": "fit_toolweb",
        "quick": a.quick,
        "data": str(mesh_dir),
        "n_files": len(files),
        "n_files_available": n_files_all,
        "n_segments": len(segs),
        "n_skipped": len(skipped),
        "skipped_segments": skipped,
        "points_per_segment": {"median": float(np.median(npts)), "min": int(npts.min()), "max": int(npts.max()),
                               "fitted_on_at_most": cfg.n_points},
        "load_s": load_s,
        "warmup_s": warm_s,
        "fit_call_s": fit_s,
        "segments_per_s": len(segs) / fit_s,
        "timing_note": ("fit_call_s excludes JIT compile (a warm-up call compiled the block size first)"
                        if warm_s is not None else "fit_call_s includes JIT compile"),
        "cores": ptool_workers(),
        "config": f"pt.FitConfig(multistart={a.multistart})",
        "relative_score": {
            "definition": "fit_score (D(P,S)+D(S,P), m) / (half the segment's bounding-box diagonal, m)",
            "median": float(np.median(rel)),
            "p10": float(np.percentile(rel, 10)),
            "p90": float(np.percentile(rel, 90)),
            "max": float(rel.max()),
            "mean": float(rel.mean()),
            "fraction_below_0.05": float(np.mean(rel < 0.05)),
            "fraction_below_0.1": float(np.mean(rel < 0.1)),
        },
        "score_floor_relative": {
            "definition": ("the relative score a perfect fit would get: D(P,S)+D(S,P) between min(n, "
                           f"{cfg.n_points}) points sampled on the fitted SQ and an independent {cfg.n_points}-point "
                           "sample of it, / segment size (the sampling floor of the score)"),
            "median": float(np.median(floor_rel)),
            "p10": float(np.percentile(floor_rel, 10)),
            "p90": float(np.percentile(floor_rel, 90)),
            "median_score_over_floor": float(np.median(rel / floor_rel)),
        },
        "fit_score_m_median": float(np.median(score)),
        "subfit_counts": {k: int(np.sum(sub == j)) for j, k in enumerate(pt.SUBFITS)},
        "by_category": by_cat,
        "worst_10": worst,
        "load_warnings": dict(warns),
        "environment": {"jax": jax.__version__, "cpu_cores": len(os.sched_getaffinity(0))
                        if hasattr(os, "sched_getaffinity") else os.cpu_count()},
    }
    return emit(out, a.out)


if __name__ == "__main__":
    main()
