"""Projection speed (issue 5): seconds per tool for all five tasks with 5, 10, 15, 20 seeds.

Runs ``project_tasks`` (seeding and fitting shared by the tasks) on the built-in demo cloud
and, with ``--dataset DIR`` (repeatable), on every cloud of a dataset, after one warm-up call
(compilation reported apart). The baseline is the paper's figure: 5.36 h for the 50 ToolArtec
tools with 20 seeds (MATLAB, i5-3470), i.e. 386 s per tool.

    python benchmarks/projection_speed.py --dataset ../shared/data/toolartec_dev
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit  # noqa: E402

import ptool_jax as pt  # noqa: E402
from project import TASK_NAMES, project_tasks  # noqa: E402
from project.cli import demo_cloud  # noqa: E402

PAPER_SECONDS_PER_TOOL = 5.36 * 3600 / 50


def _time(points, mass, seeds, mode="random"):
    t0 = time.perf_counter()
    res = project_tasks(points, TASK_NAMES, mass, n_seeds=seeds, mode=mode)
    total = time.perf_counter() - t0
    stages = {k: float(np.mean([r.seconds[k] for r in res])) for k in ("task_function", "refine")}
    stages["seed_and_fit"] = res[0].seconds["seed_and_fit"]
    stages["candidates"] = res[0].seconds["candidates"]
    return total, stages, res[0].n_candidates


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="5,10,15,20")
    ap.add_argument("--dataset", action="append", default=[], help="a folder of clouds (with clouds/ inside)")
    ap.add_argument("--mode", default="random", choices=("random", "gradient"))
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "projection_speed.json"))
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    pts, mass = demo_cloud()
    t0 = time.perf_counter()
    for s in seeds:  # warm-up: compile every shape once
        project_tasks(pts, TASK_NAMES, mass, n_seeds=s, mode=args.mode)
    out = {"mode": args.mode, "tasks": list(TASK_NAMES), "warmup_compile_s": time.perf_counter() - t0,
           "paper_seconds_per_tool": PAPER_SECONDS_PER_TOOL, "demo": {}}
    for s in seeds:
        total, stages, n = _time(pts, mass, s, args.mode)
        out["demo"][str(s)] = {"seconds_per_tool_all_tasks": total, "seconds_per_task": total / len(TASK_NAMES),
                               "stages": stages, "n_candidates": n,
                               "speedup_vs_paper": PAPER_SECONDS_PER_TOOL / total}
    from project._evaluate import find_labelled_tools

    for d in args.dataset:
        _, files, masses, _ = find_labelled_tools(d)
        per = {}
        for s in seeds:
            times = []
            for name in sorted(files):
                cloud = pt.load_cloud(files[name], estimate_normals=False).points
                times.append(_time(cloud, masses[name], s, args.mode)[0])
            per[str(s)] = {"tools": len(times), "total_s": float(np.sum(times)),
                           "mean_seconds_per_tool": float(np.mean(times)), "max_seconds_per_tool": float(np.max(times)),
                           "speedup_vs_paper": PAPER_SECONDS_PER_TOOL / float(np.mean(times))}
        out[Path(d).name] = per
    out["goal"] = "under 10 s per tool for all five tasks with 20 seeds"
    emit(out, args.out)


if __name__ == "__main__":
    main()
