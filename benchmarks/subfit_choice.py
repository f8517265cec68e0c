"""Is it the choice among the sub-fits, or the sub-fits? ``PARTIAL_VIEW`` or ``ANY_VIEW`` on fit_accuracy's clouds.

For every cloud of the chosen sets and conditions (``fit_accuracy.py``'s clouds and keys), fit
with ``pt.PARTIAL_VIEW`` (``--config partial_view``), or with ``pt.ANY_VIEW`` (``any_view``:
then only the clouds its refit fitted, the ones chosen by ``select="points"``), score each of
the four sub-fits against the true shape, and replay tie rules for ``select="points"`` on the
sub-fits' per-point capped distances to their sample planes (each sub-fit resampled here with
a key of its own): a near-tie is a ``D(P,S)`` within ``w`` of the lowest, or (the ``z`` rules)
within 1% or within ``z`` standard errors of the per-point paired differences from the lowest;
the lowest ``D(P,S) + D(S,P)`` among the near-ties is chosen if it is lower than the lowest
``D(P,S)``'s by the rule's margin (0: if it is lower at all), else the lowest ``D(P,S)``.
``within_1pct`` was the fitter's rule before 2026-12-25; ``within_3pct_margin`` is today's
(``_fit.POINTS_WITHIN``, ``_fit.SURFACE_MARGIN``). Per cell: the fit's success, the best
sub-fit's (what any choice could reach) and each rule's. Prints JSON.

    PTOOL_DATA=../shared/data python benchmarks/subfit_choice.py --sets paraboloid --conditions c_noise
    PTOOL_DATA=../shared/data python benchmarks/subfit_choice.py --config any_view --seed 1 \
        --sets plain,tapered,bent,paraboloid --conditions a_clean,b_partial,c_noise,d_outlier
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

#: name -> (near-tie kind "w" or "z", its width, the margin on D(P,S) + D(S,P)).
RULES = {"within_1pct": ("w", 0.01, 0.0), "within_3pct": ("w", 0.03, 0.0), "z1": ("z", 1.0, 0.0),
         "z2": ("z", 2.0, 0.0), "z3": ("z", 3.0, 0.0),
         "within_3pct_margin": ("w", _fit.POINTS_WITHIN, _fit.SURFACE_MARGIN)}
CONFIGS = {"partial_view": pt.PARTIAL_VIEW, "any_view": pt.ANY_VIEW}


def inliers_and_cap(P: np.ndarray) -> tuple[np.ndarray, float]:
    """``P``'s inliers ``(N,)`` under ``PARTIAL_VIEW`` and the cap on each point's distance (m)."""
    inl = np.asarray(_fit._inliers(P, np.ones(len(P)), pt.PARTIAL_VIEW))
    return inl, float(_fit._truncation(P, inl))


def per_point(P: np.ndarray, inl: np.ndarray, cap: float, sq: pt.Superquadric) -> np.ndarray:
    """``(N,)`` the capped distance of each inlier of ``P`` to ``sq``'s sample planes (NaN off the
    inliers ``inl``, :func:`inliers_and_cap`): the per-point terms of the ``select="points"`` score."""
    return np.where(inl > 0, fa.point_distances(sq, P, key=7, cap=cap), np.nan)


def choose(per: list[np.ndarray], sym: np.ndarray, rule: tuple[str, float, float]) -> int:
    """Index of the sub-fit a tie rule of :data:`RULES` chooses (``per``: each sub-fit's
    :func:`per_point`; ``sym``: their ``D(P,S) + D(S,P)``)."""
    cand = np.array([np.nanmean(p) for p in per])
    b = int(np.argmin(cand))
    near = cand <= (1.0 + (rule[1] if rule[0] == "w" else 0.01)) * cand[b]
    if rule[0] == "z":
        for k in range(len(per)):
            d = per[k] - per[b]
            d = d[np.isfinite(d)]
            near[k] |= d.mean() <= rule[1] * d.std(ddof=1) / sqrt(len(d))
    least = int(np.argmin(np.where(near, sym, np.inf)))
    return least if sym[least] < (1.0 - rule[2]) * sym[b] else b


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="tapered,bent,paraboloid")
    ap.add_argument("--conditions", default="b_partial,c_noise,d_outlier")
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--config", choices=sorted(CONFIGS), default="partial_view")
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    sets = a.sets.split(",")
    data, _ = fa.build_sets(sets, a.n, None, a.seed)
    key = jax.random.key(a.seed)
    cells = {}
    for s in sets:
        gts, clouds = data[s]
        for c in a.conditions.split(","):
            res, refitted = pt.fit_superquadrics(clouds[c], key, CONFIGS[a.config], return_refitted=True)
            chosen_by_points = refitted if a.config == "any_view" else np.ones(len(refitted), bool)
            fit_ok, best_ok, rule_ok, failures = [], [], {r: [] for r in RULES}, []
            for i in np.flatnonzero(chosen_by_points):
                P = np.asarray(clouds[c][i])
                subs = [jax.tree.map(lambda v, j=j: v[i][j], res.sub_sqs) for j in range(4)]
                ratios = np.array([fa.ratio(gts[i], sq) for sq in subs])
                inl, cap = inliers_and_cap(P)
                per = [per_point(P, inl, cap, sq) for sq in subs]
                sym = np.asarray(res.sub_scores[i])
                fit_ok.append(bool(ratios[int(res.subfit[i])] < fa.SUCCESS))  # res.sq is sub_sqs[subfit]
                best_ok.append(bool(ratios.min() < fa.SUCCESS))
                for r, rule in RULES.items():
                    rule_ok[r].append(bool(ratios[choose(per, sym, rule)] < fa.SUCCESS))
                if not fit_ok[-1]:
                    failures.append({"cloud": int(i), "chosen": pt.SUBFITS[int(res.subfit[i])],
                                     "subfit_ratios": dict(zip(pt.SUBFITS, np.round(ratios, 4).tolist())),
                                     "true_scale": np.round(np.asarray(gts[i].scale), 4).tolist()})
            if not fit_ok:
                continue
            cells[f"{s}/{c}"] = {"n": len(fit_ok), "fit": float(np.mean(fit_ok)),
                                 "best_subfit": float(np.mean(best_ok)),
                                 "rules": {r: float(np.mean(v)) for r, v in rule_ok.items()}, "failures": failures}
            fa.log(f"{s}/{c}: {len(fit_ok)} clouds, fit {np.mean(fit_ok):.2f}, best sub-fit {np.mean(best_ok):.2f}, "
                   + ", ".join(f"{r} {np.mean(v):.2f}" for r, v in rule_ok.items()))
    out = {"benchmark": "subfit_choice", "config": f"pt.{a.config.upper()}", "seed": a.seed, "n": a.n,
           "success": f"surface_chamfer / max true scale < {fa.SUCCESS}", "rules": RULES, "cells": cells}
    text = json.dumps(out, indent=1)
    print(text)
    if a.out:
        Path(a.out).write_text(text + "\n")
    return out


if __name__ == "__main__":
    main()
