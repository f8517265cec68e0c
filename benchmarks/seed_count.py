"""How many seeds projection needs, judged on ToolWeb with paired bootstrap intervals (JSON).

Why: the dev-scan ablation (``evaluation_ablations.py``, 10 tools) once ranked 5 seeds
best on every measure, where one tool changing category moves Metric 1 by 0.02-0.03.
This benchmark asks the same question on the 113 ToolWeb meshes with a mass, and says
how large a difference has to be before it is more than the sampling of tools: it
projects every mesh once per seed count (the vote's candidates, cached per seed count
under ``--cache/seeds_<n>``, the same cache format as ``vote_weights.py``), replays the
vote per task weight, and reports per seed count and task the accuracy of the shipped
task function's categories and the Spearman correlation of the winner's raw output with
the ToolWeb targets (as ``vote_weights.py``), plus, against the reference seed count
(``--reference``, the default 20), the mean-over-tasks differences with 95% intervals
from a paired bootstrap over the tools (the same resampled tools for both seed counts).

ToolWeb only: the test scans are never used.

    python benchmarks/seed_count.py --cache /tmp/ptool_seed_count --seeds 5,10,20
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit, log  # noqa: E402
from sims_calibration import targets  # noqa: E402
from vote_weights import paired_bootstrap, replay, task_scores, toolweb_candidates  # noqa: E402

from project import DEFAULT_WEIGHTS, TASK_NAMES, resolve_task_function  # noqa: E402
from project import _metrics as metrics  # noqa: E402

TASK_WEIGHTS = tuple(sorted({0.0, 0.25, 0.5, 1.0, DEFAULT_WEIGHTS[1]}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", default="/tmp/ptool_seed_count", help="folder with one candidate cache per seed count")
    ap.add_argument("--seeds", default="5,10,20", help="seed counts, comma-separated")
    ap.add_argument("--reference", type=int, default=20, help="the seed count the others are compared with")
    ap.add_argument("--draws", type=int, default=2000, help="bootstrap draws")
    ap.add_argument("--limit", type=int, default=None, help="only the first N meshes (smoke test)")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "seed_count.json"))
    args = ap.parse_args()
    seeds = sorted({int(s) for s in args.seeds.split(",")} | {args.reference})
    t0 = time.perf_counter()
    runs = {n: toolweb_candidates(Path(args.cache) / f"seeds_{n}", n, limit=args.limit) for n in seeds}
    names, tool_ref, data, use, _ = runs[args.reference]
    if any(r[3] != use for r in runs.values()):
        raise RuntimeError("the seed counts' caches cover different meshes")
    out = {"n_tools": len(use), "seeds": seeds, "reference": args.reference, "task_weights": list(TASK_WEIGHTS),
           "default_weights": list(DEFAULT_WEIGHTS), "seconds_candidates": time.perf_counter() - t0, "tasks": {},
           "mean_over_tasks": {}, "vs_reference": {}}
    raw, cat, truth = {}, {}, {}  # (n_seeds, weight) -> task -> (n_task,)
    for task in TASK_NAMES:
        name, tf = resolve_task_function(task)
        target, source = targets(task, names, tool_ref, data)
        ok = target[use] > 0
        truth[task] = target[use][ok]
        rows = {}
        for n, (_, _, _, _, cands) in runs.items():
            scored = {i: task_scores(name, tf, c) for i, c in cands.items()}
            for w in TASK_WEIGHTS:
                v, c = (x[ok] for x in replay(cands, scored, use, w, tf))
                raw.setdefault((n, w), {})[task], cat.setdefault((n, w), {})[task] = v, c
                rows.setdefault(str(n), {})[str(w)] = {"accuracy": metrics.accuracy(cat[(n, w)][task], truth[task]),
                                                       "spearman": metrics.spearman(v, truth[task])}
        out["tasks"][task] = {"target": source, "n_tools": int(ok.sum()), "by_seeds": rows}
    for n in seeds:
        out["mean_over_tasks"][str(n)] = {
            str(w): {m: float(np.mean([out["tasks"][k]["by_seeds"][str(n)][str(w)][m] or 0.0 for k in TASK_NAMES]))
                     for m in ("accuracy", "spearman")} for w in TASK_WEIGHTS}
    for n in seeds:
        if n == args.reference:
            continue
        out["vs_reference"][str(n)] = {str(w): {
            "spearman": paired_bootstrap(metrics.spearman, raw[(args.reference, w)], raw[(n, w)], truth, args.draws),
            "accuracy": paired_bootstrap(metrics.accuracy, cat[(args.reference, w)], cat[(n, w)], truth, args.draws),
        } for w in TASK_WEIGHTS}
        for w in TASK_WEIGHTS:
            d = out["vs_reference"][str(n)][str(w)]
            log(f"{n} - {args.reference} seeds, task weight {w}: Spearman {d['spearman']['difference']:+.3f} "
                f"{np.round(d['spearman']['ci95'], 3)}, accuracy {d['accuracy']['difference']:+.3f} "
                f"{np.round(d['accuracy']['ci95'], 3)}")
    out["seconds"] = time.perf_counter() - t0
    emit(out, args.out)


if __name__ == "__main__":
    main()
