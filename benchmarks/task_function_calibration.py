"""Calibrate the shipped task functions' category thresholds on ToolWeb (tool level), as JSON.

Each ToolWeb tool's score is the best predicted output over the p-tools of ptool's own
extraction of its mesh (what projection sees); the thresholds maximise the agreement with
the target categories (human labels for hammering, lifting, scooping; for rolling and
cutting the categories the authors' Gazebo outputs imply with the original thresholds, as
in ``sims_calibration.py``). ``--write`` stores them in ``train/models/<task>.npz``.
ToolWeb only: the test scans are never used.

    python benchmarks/task_function_calibration.py --ptools /tmp/ours_ptools.npz --write
"""

from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit  # noqa: E402
from projection_calibration import toolweb_meshes  # noqa: E402
from sims_calibration import reference, targets  # noqa: E402

import ptool_jax as pt  # noqa: E402
from sims_mjx import TASK_NAMES  # noqa: E402
from sims_mjx._calibration import best_per_tool  # noqa: E402
from sims_mjx._simulate import categorize  # noqa: E402
from train import TaskFunction, calibrate_thresholds  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "train" / "models"


def our_ptools(path: str | None, names: list[str], masses: np.ndarray):
    """``(vectors (K, 25), tool index (K,))`` of ptool's extraction of every ToolWeb mesh."""
    if path and Path(path).is_file():
        d = np.load(path)
        hit = [pt.match_label_name(str(n), names) for n in d["names"]]
        idx = np.array([names.index(h) if h is not None else -1 for h in hit])  # -1: mesh not in the reference
        tool = idx[d["tool"]]
        return d["vectors"][tool >= 0], tool[tool >= 0]
    data = pt.find_data_dir()
    V, tool = [], []
    for i, (n, m, mesh) in enumerate(zip(names, masses, toolweb_meshes(names, data))):
        if mesh is None:  # three reference names (bowl_3dwh, bowl_9, bowl_10) have no mesh in the data
            print(f"note: no mesh for reference tool {n}; skipped", file=sys.stderr)
            continue
        e = pt.extract_ptools(mesh, float(m), key=0)
        V.append(e.vectors)
        tool += [i] * len(e.vectors)
    V, tool = np.concatenate(V), np.array(tool)
    if path:
        np.savez(path, vectors=V, tool=tool, names=np.array(names))
    return V, tool


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ptools", default=None, help="cache of our extracted ToolWeb p-tools (.npz)")
    ap.add_argument("--tasks", default=",".join(TASK_NAMES))
    ap.add_argument("--write", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "task_function_calibration.json"))
    args = ap.parse_args()
    Vref, names, tool_ref, data = reference()
    import scipy.io

    m = scipy.io.loadmat(str(data / "toolweb/reference/extracted_ptools_22-Nov-2017.mat"))
    masses = np.ravel(m["tool_masses"]).astype(float)
    V, tool = our_ptools(args.ptools, names, masses)
    res = {"n_tools": len(names), "n_ptools": len(V), "tasks": {}}
    for task in args.tasks.split(","):
        target, source = targets(task, names, tool_ref, data)
        tf = TaskFunction.load(task)
        old = tuple(float(x) for x in tf.thresholds)
        thr, acc, best = calibrate_thresholds(tf, V, tool, target)
        ok = np.isfinite(best) & (target > 0)
        old_acc = float(np.mean(categorize(best[ok], old) == target[ok]))
        pred = categorize(best[ok], thr)
        cm = np.zeros((4, 4), int)
        np.add.at(cm, (target[ok] - 1, pred - 1), 1)
        res["tasks"][task] = {"label_source": tf.metadata.get("label_source"), "target": source,
                              "thresholds": list(thr), "accuracy": acc, "previous_thresholds": list(old),
                              "previous_accuracy": old_acc, "n_tools": int(ok.sum()), "confusion": cm.tolist(),
                              "constant_accuracy": max(float(np.mean(target[ok] == c)) for c in range(1, 5))}
        if args.write:
            tf.thresholds = np.asarray(thr, np.float64)
            tf.metadata["threshold_calibration"] = {
                "date": datetime.date.today().isoformat(), "target": source, "accuracy": acc, "n_tools": int(ok.sum()),
                "previous_thresholds": list(old), "how": "benchmarks/task_function_calibration.py: best predicted "
                "output over each ToolWeb tool's p-tools (ptool's extraction)"}
            tf.save(MODELS / f"{task}.npz")
    out = Path(args.out)
    if out.is_file():  # keep the other tasks' entries of an earlier run
        import json

        res["tasks"] = {**json.loads(out.read_text()).get("tasks", {}), **res["tasks"]}
    emit(res, args.out)


if __name__ == "__main__":
    main()
