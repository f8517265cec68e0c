"""Retrain a task function on ptool's current simulation labels and compare it with the shipped one, as JSON.

Labels (resumably, ``--labels DIR``) the 1564 reference p-tools and ptool's own extraction
of the ToolWeb meshes (``task_function_calibration.our_ptools``, cached with ``--ptools``)
in the task's current scene, trains a task function on them (no balancing: the shipped
sim-trained rolling and cutting models were trained this way), and ranks the ToolWeb
tools with it and with the shipped model the way ``task_function_calibration.py`` does:
each tool's best predicted output over our extracted p-tools, thresholds fitted to the
targets, accuracy and Spearman. ToolWeb only; the test scans are never used. Nothing is
shipped: the new model is written to ``--model-dir`` for a person to compare and copy.
``--log1p`` trains on ``log(1 + output)`` instead (``train_task(output="log1p")``: outputs
below 0 taken as 0, the scene's thresholds transformed the same way): for counts such as
scooping's grains, most of them 0, on which a GP of the raw counts fits a degenerate
amplitude (measured 2026-12-24: its hyperparameters at their bounds and a holdout RMSE of 51
grains against the constant's 1.7).

    python benchmarks/sim_task_function.py --task rolling_dough --labels /tmp/ptool_labels \\
        --ptools /tmp/ours_ptools.npz --out benchmarks/results/sim_task_function_rolling_dough.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy.io
from scipy.stats import spearmanr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit  # noqa: E402
from sims_calibration import reference, targets  # noqa: E402
from task_function_calibration import our_ptools  # noqa: E402

from sims_mjx import label_ptools  # noqa: E402
from sims_mjx.tasks import get_task  # noqa: E402
from train import TaskFunction, calibrate_thresholds, train_task  # noqa: E402
from train._dataset import thresholds_for  # noqa: E402


def lookup_labeller(vectors: np.ndarray, outputs: np.ndarray, failed: np.ndarray):
    """A ``train_task`` labeller that returns the known ``outputs (n,)`` and ``failed (n,)`` of
    the p-tools ``vectors (n, 25)`` (asked for any of them, by exact value)."""
    row = {np.asarray(v, np.float64).tobytes(): i for i, v in enumerate(vectors)}

    def labeller(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        idx = np.array([row[np.asarray(x, np.float64).tobytes()] for x in v])
        return outputs[idx], failed[idx]

    return labeller


def tool_level(tf, vectors: np.ndarray, tool: np.ndarray, target: np.ndarray) -> dict:
    """Accuracy (fitted thresholds) and Spearman of each tool's best predicted output against ``target``."""
    thr, acc, best = calibrate_thresholds(tf, vectors, tool, target)
    ok = np.isfinite(best) & (target > 0)
    return {"accuracy": float(acc), "spearman": float(spearmanr(best[ok], target[ok]).statistic),
            "thresholds": [float(t) for t in thr], "n_tools": int(ok.sum())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", required=True)
    ap.add_argument("--labels", default="/tmp/ptool_labels", help="folder of the resumable simulation labels")
    ap.add_argument("--ptools", default="/tmp/ours_ptools.npz", help="cache of our extracted ToolWeb p-tools")
    ap.add_argument("--model-dir", default="/tmp/ptool_task_functions", help="where the new model is written")
    ap.add_argument("--chunk", type=int, default=128, help="labelling chunk size (part of the resume key)")
    ap.add_argument("--log1p", action="store_true", help="train on log(1 + output) (counts)")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args()
    task = args.task
    V, names, tool_ref, data = reference()
    m = scipy.io.loadmat(str(data / "toolweb/reference/extracted_ptools_22-Nov-2017.mat"))
    Vo, tool_o = our_ptools(args.ptools, names, np.ravel(m["tool_masses"]).astype(float))
    # the reference labels share sims_calibration.py's folder and chunking (resumed, not redone)
    r_ref = label_ptools(V, task, f"{args.labels}/{task}", chunk=args.chunk, progress=False)
    r_own = label_ptools(Vo, task, f"{args.labels}/{task}_own", chunk=args.chunk, progress=False)
    allv = np.concatenate([V, Vo])
    out = np.concatenate([r_ref.output, r_own.output])
    failed = np.concatenate([r_ref.failed, r_own.failed])
    res = train_task(task, labels="sim", labeller=lookup_labeller(allv, out, failed), vectors=allv,
                     out_dir=args.model_dir, balance=False,
                     thresholds=thresholds_for(task, "sim"), output="log1p" if args.log1p else "raw")
    target, source = targets(task, names, tool_ref, data)
    emit({
        "benchmark": "sim_task_function", "task": task, "log1p": bool(args.log1p),
        "scene_version": int(getattr(get_task(task), "SCENE_VERSION", 1)),
        "target": source, "n_labelled": int(len(allv)), "n_failed": int(failed.sum()),
        "holdout": {"rmse": float(res.holdout_rmse), "accuracy": float(res.holdout_accuracy),
                    "baseline_accuracy": float(res.baseline_accuracy), "baseline_rmse": float(res.baseline_rmse)},
        "model": str(res.path),
        "tool_level": {"shipped": tool_level(TaskFunction.load(task), Vo, tool_o, target),
                       "retrained": tool_level(res.task_function, Vo, tool_o, target)},
        "train_seconds": float(res.timings["total"]),
    }, args.out)


if __name__ == "__main__":
    main()
