"""``ANY_VIEW`` with more draws in its refit, side by side with today's on the same clouds and keys.

``pt.ANY_VIEW``'s refit runs its solver ``draws`` times on each cloud it refits (``FitConfig.draws``,
``_fit.REFIT_DRAWS`` = 2), each draw on another subset of the points, and each sub-fit is the best
of its draws by its score on the inliers. Draws 0 and 1 are the same with more draws, so a third
draw can only replace a sub-fit by a lower-scoring one (which can still change the choice among
the four). This runs ``fit_accuracy.py``'s clouds (its ``build_sets``: the shared plain clouds and
the generated tapered, bent and superparaboloid sets) through ``ANY_VIEW`` with each number of
draws and reports, per seed x set x condition, each one's success rate (surface Chamfer over the
largest true scale below 0.02) and ms per fit (all cores, after a warm-up call on the same clouds,
so compilation is left out), with the clouds won and lost against the first.

Run (from the repository root; shared data for the plain set)::

    .venv/bin/python benchmarks/refit_draws.py --draws 2,3 --seeds 0,1 --out refit_draws.json

Prints one JSON object on stdout; progress goes to stderr.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as fit_accuracy.py: threaded BLAS on tiny SVDs is slow
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fit_accuracy as fa  # noqa: E402

from _baseline import emit, log  # noqa: E402

import ptool_jax as pt  # noqa: E402


def with_draws(draws: int) -> pt.Fallback:
    """``pt.ANY_VIEW`` with ``draws`` draws in its refit."""
    return pt.ANY_VIEW._replace(then=pt.ANY_VIEW.then._replace(draws=draws))


def run_cell(gts: list, clouds: list, key: jax.Array, cfg: pt.Fallback) -> dict:
    """Success rate, ms per fit and every ratio of one cell under ``cfg``."""
    jax.block_until_ready(pt.fit_superquadrics(clouds, key, cfg))  # warm-up: compiles its blocks
    t0 = time.perf_counter()
    res = jax.block_until_ready(pt.fit_superquadrics(clouds, key, cfg))
    wall = time.perf_counter() - t0
    r = fa.fit_ratios(gts, res.sq)
    return {"success": float(np.mean(np.array(r) < fa.SUCCESS)), "ms_per_fit": 1000.0 * wall / len(gts),
            "ratios": [round(x, 5) for x in r]}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--draws", default="2,3", help="draws to compare; the first is the reference")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--sets", default=",".join(fa.SETS))
    ap.add_argument("--conditions", default="b_partial,c_noise,d_outlier")
    ap.add_argument("--n", type=int, default=50, help="shapes per generated set")
    ap.add_argument("--out", help="also write the JSON here")
    a = ap.parse_args(argv)
    draws = [int(d) for d in a.draws.split(",")]
    if len(draws) < 2 or min(draws) < 1:
        ap.error("--draws needs at least two positive numbers")
    conditions = a.conditions.split(",")
    cells = {}
    t_start = time.perf_counter()
    for seed in [int(s) for s in a.seeds.split(",")]:
        sets, _ = fa.build_sets(a.sets.split(","), a.n, None, seed)
        key = jax.random.key(seed)
        for s, (gts, clouds) in sets.items():
            for c in conditions:
                cell = {f"draws{d}": run_cell(gts, clouds[c], key, with_draws(d)) for d in draws}
                ref = np.array(cell[f"draws{draws[0]}"]["ratios"])
                for d in draws[1:]:
                    r = np.array(cell[f"draws{d}"]["ratios"])
                    cell[f"won_{d}"] = [int(i) for i in np.flatnonzero((ref >= fa.SUCCESS) & (r < fa.SUCCESS))]
                    cell[f"lost_{d}"] = [int(i) for i in np.flatnonzero((ref < fa.SUCCESS) & (r >= fa.SUCCESS))]
                cells[f"seed{seed}/{s}/{c}"] = cell
                log(f"seed {seed} {s:10s} {c:10s} " + "  ".join(
                    f"{d} draws {cell[f'draws{d}']['success']:.2f} ({cell[f'draws{d}']['ms_per_fit']:.1f} ms/fit)"
                    for d in draws) + "  " + " ".join(
                    f"won {cell[f'won_{d}']} lost {cell[f'lost_{d}']}" for d in draws[1:]))
    out = {
        "benchmark": "refit_draws",
        "metric": "surface_chamfer(true, fitted) / max(true scale); success = ratio < 0.02",
        "configs": {f"draws{d}": f"pt.ANY_VIEW with then.draws={d}" for d in draws},
        "cells": cells,
        "total_s": time.perf_counter() - t_start,
    }
    return emit(out, a.out)


if __name__ == "__main__":
    main()
