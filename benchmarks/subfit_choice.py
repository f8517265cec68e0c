"""Is it the choice among the sub-fits, or the sub-fits? ``PARTIAL_VIEW`` on fit_accuracy's clouds.

For every cloud of the chosen sets and conditions (``fit_accuracy.py``'s clouds and keys), fit
with ``pt.PARTIAL_VIEW`` (which ``pt.ANY_VIEW`` refits every failed cloud with), score each of
the four sub-fits against the true shape, and replay tie rules for ``select="points"`` on the
sub-fits' per-point capped distances to their sample planes (each sub-fit resampled here with
a key of its own): a near-tie is a ``D(P,S)`` within ``w`` of the lowest (today's rule: 1%), or
(the ``z`` rules) within 1% or within ``z`` standard errors of the per-point paired differences
from the lowest; the lowest
``D(P,S) + D(S,P)`` among the near-ties is chosen. Per cell: the fit's success, the best
sub-fit's (what any choice could reach) and each rule's. Prints JSON.

    PTOOL_DATA=../shared/data python benchmarks/subfit_choice.py --sets paraboloid --conditions c_noise
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as fit_accuracy.py: threaded BLAS on tiny SVDs is slow
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from math import sqrt  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fit_accuracy as fa  # noqa: E402

import ptool_jax as pt  # noqa: E402
from ptool_jax import _fit  # noqa: E402

RULES = {"within_1pct": ("w", _fit.SIMPLER_WITHIN), "within_3pct": ("w", 0.03), "z1": ("z", 1.0), "z2": ("z", 2.0),
         "z3": ("z", 3.0)}


def inliers_and_cap(P: np.ndarray) -> tuple[np.ndarray, float]:
    """``P``'s inliers ``(N,)`` under ``PARTIAL_VIEW`` and the cap on each point's distance (m)."""
    inl = np.asarray(_fit._inliers(P, np.ones(len(P)), pt.PARTIAL_VIEW))
    return inl, float(_fit._truncation(P, inl))


def per_point(P: np.ndarray, inl: np.ndarray, cap: float, sq: pt.Superquadric) -> np.ndarray:
    """``(N,)`` the capped distance of each inlier of ``P`` to ``sq``'s sample planes (NaN off the
    inliers ``inl``, :func:`inliers_and_cap`): the per-point terms of the ``select="points"`` score."""
    return np.where(inl > 0, fa.point_distances(sq, P, key=7, cap=cap), np.nan)


def choose(per: list[np.ndarray], sym: np.ndarray, rule: tuple[str, float]) -> int:
    """Index of the sub-fit a tie rule chooses (``per``: each sub-fit's :func:`per_point`)."""
    cand = np.array([np.nanmean(p) for p in per])
    b = int(np.argmin(cand))
    near = cand <= (1.0 + (rule[1] if rule[0] == "w" else _fit.SIMPLER_WITHIN)) * cand[b]
    if rule[0] == "z":
        for k in range(len(per)):
            d = per[k] - per[b]
            d = d[np.isfinite(d)]
            near[k] |= d.mean() <= rule[1] * d.std(ddof=1) / sqrt(len(d))
    return int(np.argmin(np.where(near, sym, np.inf)))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="tapered,bent,paraboloid")
    ap.add_argument("--conditions", default="b_partial,c_noise,d_outlier")
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    sets = a.sets.split(",")
    data, _ = fa.build_sets(sets, a.n, None, a.seed)
    key = jax.random.key(a.seed)
    cells = {}
    for s in sets:
        gts, clouds = data[s]
        for c in a.conditions.split(","):
            res = pt.fit_superquadrics(clouds[c], key, pt.PARTIAL_VIEW)
            fit_ok, best_ok, rule_ok, failures = [], [], {r: [] for r in RULES}, []
            for i, P in enumerate(clouds[c]):
                subs = [jax.tree.map(lambda v, j=j: v[i][j], res.sub_sqs) for j in range(4)]
                ratios = np.array([fa.ratio(gts[i], sq) for sq in subs])
                P = np.asarray(P)
                inl, cap = inliers_and_cap(P)
                per = [per_point(P, inl, cap, sq) for sq in subs]
                sym = np.asarray(res.sub_scores[i])
                fit_ok.append(bool(ratios[int(res.subfit[i])] < fa.SUCCESS))  # res.sq is sub_sqs[subfit]
                best_ok.append(bool(ratios.min() < fa.SUCCESS))
                for r, rule in RULES.items():
                    rule_ok[r].append(bool(ratios[choose(per, sym, rule)] < fa.SUCCESS))
                if not fit_ok[-1]:
                    failures.append({"cloud": i, "chosen": pt.SUBFITS[int(res.subfit[i])],
                                     "subfit_ratios": dict(zip(pt.SUBFITS, np.round(ratios, 4).tolist())),
                                     "true_scale": np.round(np.asarray(gts[i].scale), 4).tolist()})
            cells[f"{s}/{c}"] = {"fit": float(np.mean(fit_ok)), "best_subfit": float(np.mean(best_ok)),
                                 "rules": {r: float(np.mean(v)) for r, v in rule_ok.items()}, "failures": failures}
            fa.log(f"{s}/{c}: fit {np.mean(fit_ok):.2f}, best sub-fit {np.mean(best_ok):.2f}, "
                   + ", ".join(f"{r} {np.mean(v):.2f}" for r, v in rule_ok.items()))
    out = {"benchmark": "subfit_choice", "config": "pt.PARTIAL_VIEW", "seed": a.seed, "n": a.n,
           "success": f"surface_chamfer / max true scale < {fa.SUCCESS}", "rules": RULES, "cells": cells}
    text = json.dumps(out, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
    return out


if __name__ == "__main__":
    main()
