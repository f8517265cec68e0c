"""Category thresholds fitted for accuracy, balanced accuracy or the paper's Metric 1, judged on ToolWeb (JSON).

Why: on the dev scans and on ToolWeb a constant prediction of 2 scores a higher Metric 1 than
projection with the shipped thresholds. Metric 1 is ``1 - (category - target)^2 / 9`` per
tool: a 1-for-4 swap costs everything, a near miss little, so thresholds chosen for accuracy
(the shipped ones) and thresholds chosen for Metric 1 trade one measure against the other.
This benchmark measures the trade. Per task and objective of
``sims_mjx._calibration.OBJECTIVES`` it fits the three thresholds to the shipped statistic (each
ToolWeb tool's best predicted output over ptool's own extracted p-tools, as
``task_function_calibration.py``), in sample and cross-validated over the tools (5 folds), and
applies them to projection's winners on the 113 ToolWeb meshes (``gradient_vs_random.py``'s
``random_20`` projection, cached under ``--cache``): Metric 1, accuracy and balanced accuracy
per task, their means over the tasks against the shipped thresholds (paired bootstrap over the
tools, 95% intervals), and the constant-2 Metric 1. With ``--dev FILE ...`` (committed
``ptool evaluate`` results, e.g. ``results/evaluation_toolkinect.json``) it also re-draws the
categories of those results' raw outputs under each objective's in-sample thresholds: reported,
never used for a choice.

    python benchmarks/threshold_objectives.py --dev benchmarks/results/evaluation_toolkinect.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit, log  # noqa: E402
from gradient_vs_random import assess  # noqa: E402
from sims_calibration import targets  # noqa: E402
from task_function_calibration import our_ptools  # noqa: E402
from vote_weights import paired_bootstrap, toolweb_tools  # noqa: E402

from project import TASK_NAMES  # noqa: E402
from project import _metrics as metrics  # noqa: E402
from sims_mjx._calibration import OBJECTIVES, fit_thresholds  # noqa: E402
from sims_mjx._simulate import categorize  # noqa: E402
from train import TaskFunction  # noqa: E402
from train._calibrate import best_outputs  # noqa: E402

MEASURES = ("metric1", "accuracy", "balanced_accuracy")


def cv_thresholds(best: np.ndarray, target: np.ndarray, objective: str, folds: int = 5, seed: int = 0
                  ) -> tuple[np.ndarray, list]:
    """``(fold of each tool (T,), thresholds fitted without each fold)``."""
    fold = np.random.default_rng(seed).permutation(len(best)) % folds
    return fold, [fit_thresholds(best, np.where(fold == f, 0, target), objective=objective)[0] for f in range(folds)]


def scores(pred: np.ndarray, truth: np.ndarray) -> dict:
    return {m: getattr(metrics, m)(pred, truth) for m in MEASURES}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ptools", default="/tmp/ptool_toolweb_ptools.npz", help="cache of ptool's extracted ToolWeb p-tools")
    ap.add_argument("--cache", default="/tmp/ptool_gradient_vs_random", help="gradient_vs_random.py's projection cache")
    ap.add_argument("--dev", nargs="*", default=[], metavar="FILE", help="ptool evaluate results to re-draw (reported)")
    ap.add_argument("--draws", type=int, default=2000, help="bootstrap draws")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "threshold_objectives.json"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    names, tool_ref, data, meshes, masses, use = toolweb_tools()
    V, tool = our_ptools(args.ptools, names, masses)
    log(f"projecting (or reading) {len(use)} ToolWeb meshes, random_20")
    runs = {i: assess(meshes[i], float(masses[i]), "random_20", Path(args.cache)) for i in use}
    kinds = ("shipped", *OBJECTIVES, *(f"cv_{o}" for o in OBJECTIVES))
    pred: dict[str, dict[str, np.ndarray]] = {k: {} for k in kinds}
    truth, out_tasks, thresholds = {}, {}, {}
    for task in TASK_NAMES:
        target, source = targets(task, names, tool_ref, data)
        tf = TaskFunction.load(task)
        best = best_outputs(tf, V, tool, len(names))
        ok = np.array([i for i in use if target[i] > 0])
        proj = np.array([runs[i]["tasks"][task]["score"] for i in ok])
        truth[task] = target[ok]
        thr = {"shipped": tuple(float(x) for x in tf.thresholds)}
        for o in OBJECTIVES:
            thr[o] = fit_thresholds(best, target, objective=o)[0]
            fold, per_fold = cv_thresholds(best, target, o)
            cv = np.zeros(len(ok), int)
            for f, th in enumerate(per_fold):  # each held-out fold's tools under the others' thresholds
                cv[fold[ok] == f] = categorize(proj[fold[ok] == f], th)
            pred[f"cv_{o}"][task] = cv
        for k, th in thr.items():
            pred[k][task] = categorize(proj, th)
        thresholds[task] = {k: list(v) for k, v in thr.items()}
        in_sample = np.isfinite(best) & (target > 0)
        out_tasks[task] = {
            "target": source, "n_tools": len(ok), "thresholds": thresholds[task],
            "projected": {k: scores(pred[k][task], truth[task]) for k in kinds},
            "best_prediction_in_sample": {k: scores(categorize(best[in_sample], v), target[in_sample])
                                          for k, v in thr.items()},
            "constant_2_metric1": metrics.metric1(np.full(len(ok), 2), truth[task])}
        log(f"{task}: " + ", ".join(f"{k} {out_tasks[task]['projected'][k]['metric1']:.3f}" for k in kinds))
    mean = {k: {m: float(np.mean([out_tasks[t]["projected"][k][m] for t in TASK_NAMES])) for m in MEASURES}
            for k in kinds}
    vs = {k: {m: paired_bootstrap(getattr(metrics, m), pred["shipped"], pred[k], truth, args.draws) for m in MEASURES}
          for k in kinds if k != "shipped"}
    dev = {}
    for f in args.dev:
        d = json.loads(Path(f).read_text())
        rows = {}
        for k in ("shipped", *OBJECTIVES):
            per = {}
            for task, v in d["tasks"].items():
                t = np.array([x["true"] for x in v["tools"].values()])
                p = categorize(np.array([x["score"] for x in v["tools"].values()]), thresholds[task][k])
                per[task] = scores(p, t)
            rows[k] = {m: float(np.mean([per[t][m] for t in per])) for m in MEASURES} | {"tasks": per}
        consts = [metrics.metric1(np.full(len(v["tools"]), 2), np.array([x["true"] for x in v["tools"].values()]))
                  for v in d["tasks"].values()]
        dev[Path(f).name] = {"by_thresholds": rows, "constant_2_metric1": float(np.mean(consts))}
    out = {"n_tools": len(use), "objectives": list(OBJECTIVES), "tasks": out_tasks, "mean_over_tasks": mean,
           "constant_2_metric1": float(np.mean([out_tasks[t]["constant_2_metric1"] for t in TASK_NAMES])),
           "vs_shipped": vs, "dev_redrawn": dev, "seconds": time.perf_counter() - t0}
    emit(out, args.out)


if __name__ == "__main__":
    main()
