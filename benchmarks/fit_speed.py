"""Fitting throughput: ptool fits per second vs batch size, and the scipy trf baseline.

What it measures: ``pt.fit_superquadrics`` on random plain superellipsoid clouds of
1000 surface points (``pt.sample_surface``; random_sq recipe: scales U(0.02, 0.12) m,
e1, e2 U(0.1, 1.9), uniformly random rotation), with the default ``pt.FitConfig()``
(all four sub-fits: plain, tapered, bent, paraboloid), for batches of 1, 64, 200 and
1000 clouds (``--batches``). Per batch: the first call (includes JIT compilation
when a new block size is needed), then ``--repeats`` timed calls on the same clouds
(default: 5 for batch 1, 3 up to 64, else 1); fits/s = batch / fastest timed call;
``first_minus_timed_s`` = first call - fastest timed call (the JIT compile time
for the first batch of each block size, ~0 otherwise). The baseline is the scipy
``least_squares(method="trf")`` Solina-Bajcsy fit of ``_baseline.py`` (one core, one
fit per call, after one warm-up fit) on the first 50 of the same clouds. Prints
ptool fits/s per batch, scipy fits/s, the ratio ptool(batch 200) / scipy, and the
number of CPU cores used, next to the goal: 300 fits/s at batch 200 (stretch 700);
EMS (Liu et al. 2022) ~35 fits/s per core (28 ms per clean fit).

Run (from the repository root)::

    .venv/bin/python benchmarks/fit_speed.py --out fit_speed.json   # full
    .venv/bin/python benchmarks/fit_speed.py --quick                 # smoke test (< 1 min)
    .venv/bin/python benchmarks/fit_speed.py --batches 200 --against paraboloid_distance=sampson

``--against FIELD=VALUE`` (repeatable; ``--against PARTIAL_VIEW`` for that preset; ``--against
ANY_VIEW``, alone, for the :data:`ptool_jax.ANY_VIEW` fallback) also
times ``FitConfig(FIELD=VALUE, ...)`` at batch 200 (else the largest batch), calls of the
two configurations alternating (``--rounds`` each), and reports both rates and the median
per-round time ratio (the defaults over the other): on this machine's drifting speed, the
way to see a change of a few percent.

Prints one JSON object on stdout; progress goes to stderr.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # threaded BLAS makes scipy's small SVDs 20-50x
os.environ.setdefault("OMP_NUM_THREADS", "1")  # slower on a busy 2-core machine (measured)

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ptool_jax as pt  # noqa: E402
from _baseline import emit, log, ptool_workers, random_sq, scipy_trf_fit  # noqa: E402

GOAL = {
    "ptool_fits_per_s_at_batch_200": 300,
    "stretch": 700,
    "EMS_fits_per_s_per_core": 35,
    "EMS_source": "shared/data/synthetic_sq/README.md: 28 ms per clean fit, one fit per call",
}


def make_clouds(n: int, n_points: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        sq = random_sq(rng, "plain")
        out.append(np.asarray(pt.sample_surface(sq, jax.random.key(seed * 1_000_003 + i), n_points).points))
    return out


def _parse_fields(pairs: list[str]) -> dict:
    """``["field=value", ...]`` -> FitConfig keyword arguments (ints, floats, booleans and
    strings; a comma makes a tuple of strings). ``PARTIAL_VIEW`` stands for the fields in which
    :data:`ptool_jax.PARTIAL_VIEW` differs from the defaults."""
    fields = pt.FitConfig._fields
    out = {}
    for pair in pairs:
        if pair == "PARTIAL_VIEW":
            out.update({f: getattr(pt.PARTIAL_VIEW, f) for f in fields
                        if getattr(pt.PARTIAL_VIEW, f) != getattr(pt.FitConfig(), f)})
            continue
        name, sep, value = pair.partition("=")
        if not sep or name not in fields:
            raise SystemExit(f"--against {pair!r}: expected FIELD=VALUE with FIELD one of {sorted(fields)}")
        default = getattr(pt.FitConfig(), name)
        if isinstance(default, bool):
            out[name] = value.lower() in ("1", "true", "yes")
        elif isinstance(default, (int, float)):
            out[name] = type(default)(value)
        elif isinstance(default, tuple):
            out[name] = tuple(v for v in value.split(",") if v)
        else:
            out[name] = value
    return out


def _against(pairs: list[str], clouds: list, key, cfg, rounds: int) -> dict:
    """The defaults and ``FitConfig(**pairs)`` on the same clouds, calls alternating (the
    order swapped every round), each compiled first: rates and per-round time ratios."""
    if pairs == ["ANY_VIEW"]:  # the whole pt.ANY_VIEW fallback (defaults, then PARTIAL_VIEW)
        fields, other = "ANY_VIEW", pt.ANY_VIEW
    else:
        fields = _parse_fields(pairs)
        other = cfg._replace(**fields).check()
    configs = {"defaults": cfg, "against": other}
    for c in configs.values():
        jax.block_until_ready(pt.fit_superquadrics(clouds, key, c))
    times = {k: [] for k in configs}
    for r in range(rounds):
        for name in (("defaults", "against") if r % 2 == 0 else ("against", "defaults")):
            t0 = time.perf_counter()
            jax.block_until_ready(pt.fit_superquadrics(clouds, key, configs[name]))
            times[name].append(time.perf_counter() - t0)
    ratios = [d / o for d, o in zip(times["defaults"], times["against"])]
    B = len(clouds)
    out = {"fields": fields, "batch": B, "rounds": rounds,
           "fits_per_s_best": {k: B / min(v) for k, v in times.items()},
           "fits_per_s_median": {k: B / float(np.median(v)) for k, v in times.items()},
           "time_ratio_defaults_over_against": {"median": float(np.median(ratios)), "per_round": ratios},
           "timed_calls_s": times}
    med = out["fits_per_s_median"]
    log(f"against {out['fields']}: defaults {med['defaults']:.1f}, other {med['against']:.1f} fits/s (medians); "
        f"time ratio {out['time_ratio_defaults_over_against']['median']:.3f}")
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny smoke run: batches 1,6; scipy on 5 clouds")
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--batches", default="1,64,200,1000", help="comma-separated batch sizes")
    ap.add_argument("--repeats", type=int, default=None, help="timed calls per batch (default: by size)")
    ap.add_argument("--n-scipy", type=int, default=50, help="clouds for the scipy baseline")
    ap.add_argument("--n-points", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--against", action="append", default=[], metavar="FIELD=VALUE",
                    help="also time FitConfig(FIELD=VALUE) (or PARTIAL_VIEW, or ANY_VIEW alone) at batch 200, alternating with the defaults")
    ap.add_argument("--rounds", type=int, default=10, help="alternating calls of each config for --against")
    a = ap.parse_args(argv)
    if a.quick:
        a.batches, a.n_scipy = "1,6", 5
    batches = [int(b) for b in a.batches.split(",") if b]
    cfg = pt.FitConfig()
    workers = ptool_workers()
    t_start = time.perf_counter()

    n_clouds = max(batches + [a.n_scipy])
    log(f"generating {n_clouds} clouds of {a.n_points} points")
    clouds = make_clouds(n_clouds, a.n_points, a.seed)
    key = jax.random.key(a.seed)

    ptool = {}
    for B in batches:
        cl = clouds[:B]
        reps = a.repeats or (5 if B == 1 else 3 if B <= 64 else 1)
        t0 = time.perf_counter()
        jax.block_until_ready(pt.fit_superquadrics(cl, key, cfg))
        first = time.perf_counter() - t0
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            res = jax.block_until_ready(pt.fit_superquadrics(cl, key, cfg))
            times.append(time.perf_counter() - t0)
        best = min(times)
        sub = np.asarray(res.subfit)
        ptool[str(B)] = {
            "batch": B,
            "blocks": {str(b): -(-B // b) if b == pt._fit._block_size(B, workers) else 0 for b in pt._fit.BLOCK_SIZES},
            "fits_per_s": B / best,
            "fits_per_s_per_core": B / best / workers,
            "ms_per_fit": 1000.0 * best / B,
            "timed_calls_s": times,
            "first_call_s": first,
            "first_minus_timed_s": first - best,
            "median_fit_score_m": float(np.median(np.asarray(res.fit_score))),
            "subfit_counts": {k: int(np.sum(sub == j)) for j, k in enumerate(pt.SUBFITS)},
        }
        log(f"ptool batch {B:5d} (blocks {ptool[str(B)]['blocks']}): {B / best:8.1f} fits/s  "
            f"first call {first:.2f} s, timed {best:.3f} s")

    # compile time of the block sizes a batch was the first to need
    compile_s, seen = {}, set()
    for B in batches:
        new = sorted(int(b) for b, n in ptool[str(B)]["blocks"].items() if n and int(b) not in seen)
        if new:
            seen.update(new)
            compile_s["blocks_" + "_".join(map(str, new))] = {"batch": B,
                                                              "compile_s": ptool[str(B)]["first_minus_timed_s"]}

    n_sc = min(a.n_scipy, len(clouds))
    scipy_trf_fit(clouds[0])  # warm-up
    t0 = time.perf_counter()
    nfev = [scipy_trf_fit(c)[1]["nfev"] for c in clouds[:n_sc]]
    sc_wall = time.perf_counter() - t0
    scipy = {"n_clouds": n_sc, "fits_per_s": n_sc / sc_wall, "ms_per_fit": 1000.0 * sc_wall / n_sc,
             "median_nfev": float(np.median(nfev)), "cores": 1}
    log(f"scipy trf: {scipy['fits_per_s']:.1f} fits/s ({scipy['ms_per_fit']:.1f} ms/fit, one core)")

    ref_B = 200 if 200 in batches else max(batches)
    against = _against(a.against, clouds[:ref_B], key, cfg, a.rounds) if a.against else None

    ratio = ptool[str(ref_B)]["fits_per_s"] / scipy["fits_per_s"]
    out = {
        "benchmark": "fit_speed",
        "quick": a.quick,
        "clouds": f"random plain superellipsoids, {a.n_points} surface points each",
        "config": "pt.FitConfig() (all four sub-fits)",
        "ptool_fits_per_s": {str(B): round(ptool[str(B)]["fits_per_s"], 2) for B in batches},
        "scipy_trf_fits_per_s": round(scipy["fits_per_s"], 2),
        "ratio_ptool_over_scipy": {"batch": ref_B, "ratio": ratio},
        "goal": GOAL,
        "goal_met": {
            "batch": ref_B,
            "300_fits_per_s": ptool[str(ref_B)]["fits_per_s"] >= 300,
            "700_fits_per_s": ptool[str(ref_B)]["fits_per_s"] >= 700,
            "per_core_vs_EMS_35": ptool[str(ref_B)]["fits_per_s_per_core"] / 35.0,
        },
        "compile_s": compile_s,
        "ptool": ptool,
        "scipy_trf": scipy,
        "against": against,
        "cpu": {
            "cores_available": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
            "os_cpu_count": os.cpu_count(),
            "ptool_workers": workers,
            "scipy_cores": 1,
            "processor": platform.processor() or platform.machine(),
        },
        "environment": {"jax": jax.__version__, "jax_backend": jax.default_backend(),
                        "python": platform.python_version(),
                        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")},
        "total_s": time.perf_counter() - t_start,
    }
    return emit(out, a.out)


if __name__ == "__main__":
    main()
