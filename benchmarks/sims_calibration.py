"""Calibrate the simulations' category thresholds on ToolWeb and check fidelity to Gazebo (issue 3).

Simulates (resumably, ``--labels DIR``) every task on the authors' 1564 reference p-tools of
the 116 ToolWeb meshes, takes each tool's best p-tool, fits the three thresholds per task to
the target categories (human labels: hammering, lifting, scooping; for rolling and cutting
the categories the authors' Gazebo outputs imply with the original thresholds), and reports
accuracy, confusion matrix and the Spearman correlation of ptool's outputs with the Gazebo
outputs per p-tool. ``--write`` saves the thresholds to ``sims_mjx/calibration.json``.

    python benchmarks/sims_calibration.py --labels /tmp/ptool_labels --write
"""

from __future__ import annotations

import argparse
import datetime
import glob
import json
import sys
from pathlib import Path

import numpy as np
import scipy.io
from scipy.stats import spearmanr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit  # noqa: E402

import ptool_jax as pt  # noqa: E402
from sims_mjx import TASK_NAMES, label_ptools  # noqa: E402
from sims_mjx._calibration import CALIBRATION_FILE, best_per_tool, fit_thresholds  # noqa: E402
from sims_mjx._simulate import categorize  # noqa: E402

ORIGINAL = {"hammering_nail": (0.003, 0.004, 0.0044), "lifting_pancake": (0.565, 2.0, 2.6468),
            "rolling_dough": (5.275, 6.822, 8.113), "cutting_lasagna": (0.7933, 0.8306, 0.8911),
            "scooping_grains": (1.0, 3.0, 5.0)}
HUMAN = ("hammering_nail", "lifting_pancake", "scooping_grains")


def reference():
    data = pt.find_data_dir()
    m = scipy.io.loadmat(str(data / "toolweb/reference/extracted_ptools_22-Nov-2017.mat"))
    names = [str(n[0]) if np.ndim(n) else str(n) for n in np.ravel(m["tool_names"])]
    counts = [m["ptools"][0, i].shape[0] if m["ptools"][0, i].size else 0 for i in range(len(names))]
    tool = np.repeat(np.arange(len(names)), counts)
    return np.asarray(m["all_ptools"], float), names, tool, data


def gazebo(task: str, data: Path):
    files = glob.glob(str(data / f"toolweb/reference/{task}_training_data_*.mat"))
    return np.asarray(scipy.io.loadmat(files[0])["Y"], float).ravel() if files else None


def human(task: str, names: list[str], data: Path) -> np.ndarray:
    rows = pt.load_labels(data / f"toolweb/labels/{task}.csv")
    target = np.zeros(len(names), int)
    for r in rows:
        hit = pt.match_label_name(r["name"], names)
        if hit is not None and r.get("score") is not None and target[names.index(hit)] == 0:
            target[names.index(hit)] = int(r["score"])
    return target


def targets(task: str, names: list[str], tool_ref: np.ndarray, data: Path) -> tuple[np.ndarray, str]:
    """``(target category per tool (T,), what it is)``: the human labels (hammering, lifting,
    scooping) or the categories the authors' Gazebo outputs imply with the original
    thresholds (each tool's best reference p-tool; rolling, cutting)."""
    if task in HUMAN:
        return human(task, names, data), "human labels"
    return (categorize(best_per_tool(gazebo(task, data), tool_ref, len(names)), ORIGINAL[task]),
            "Gazebo outputs, original thresholds")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--labels", default="/tmp/ptool_labels", help="folder of the resumable simulation labels")
    ap.add_argument("--tasks", default=",".join(TASK_NAMES))
    ap.add_argument("--chunk", type=int, default=128, help="labelling chunk size (part of the resume key)")
    ap.add_argument("--write", action="store_true", help="save the thresholds to sims_mjx/calibration.json")
    args = ap.parse_args()
    V, names, tool, data = reference()
    out = {"n_ptools": len(V), "n_tools": len(names), "tasks": {}}
    calib = json.loads(CALIBRATION_FILE.read_text()) if CALIBRATION_FILE.is_file() else {"tasks": {}}
    for task in args.tasks.split(","):
        r = label_ptools(V, task, f"{args.labels}/{task}", chunk=args.chunk, progress=False)
        best = best_per_tool(r.output, tool, len(names))
        y = gazebo(task, data)
        target, source = targets(task, names, tool, data)
        thr, acc = fit_thresholds(best, target)
        ok = np.isfinite(best) & (target > 0)
        pred = categorize(best, thr)
        cm = np.zeros((4, 4), int)
        np.add.at(cm, (target[ok] - 1, pred[ok] - 1), 1)
        const = max(float(np.mean(target[ok] == c)) for c in range(1, 5))
        fin = np.isfinite(r.output)
        rho = float(spearmanr(r.output[fin], y[fin]).statistic) if y is not None else None
        rec = {"thresholds": list(thr), "accuracy": acc, "constant_accuracy": const, "confusion": cm.tolist(),
               "n_tools": int(ok.sum()), "target": source, "failed_ptools": int(np.sum(r.failed)),
               "spearman_vs_gazebo": rho, "output_median": float(np.nanmedian(r.output)),
               "output_p90": float(np.nanpercentile(r.output, 90))}
        out["tasks"][task] = rec
        calib["tasks"][task] = {k: rec[k] for k in ("thresholds", "accuracy", "n_tools", "target")}
    if args.write:
        calib["version"] = int(calib.get("version", 0)) + 1
        calib["date"] = datetime.date.today().isoformat()
        calib["note"] = ("thresholds fitted by benchmarks/sims_calibration.py on the authors' reference p-tools of "
                         "the 116 ToolWeb meshes (each tool's best p-tool)")
        CALIBRATION_FILE.write_text(json.dumps(calib, indent=1) + "\n")
    path = Path(__file__).resolve().parent / "results" / "sims_calibration.json"
    if path.is_file():  # keep the other tasks' entries of an earlier run
        out["tasks"] = {**json.loads(path.read_text()).get("tasks", {}), **out["tasks"]}
    emit(out, str(path))


if __name__ == "__main__":
    main()
