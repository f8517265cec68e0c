"""How far ToolWeb's calibration targets agree with the dev scans' labels, object by object, as JSON.

Every threshold and model of ptool is fitted to ToolWeb's targets (TASKS.md, Calibration): the
human labels for hammering, lifting and scooping, and for rolling and cutting the categories
that the authors' Gazebo outputs imply with the original thresholds (each tool's best reference
p-tool). The dev scans are labelled by people who tried the real objects. This script fits
nothing and projects nothing: it sets, for each dev object that has a ToolWeb category of the
same kind of object (a hand-written map, ``KINDS``: kitchen knives, frying pans, hammers,
rolling pins, spatulas, spoons), the median ToolWeb target of that category against the dev
label, per task. A system that reproduced ToolWeb's targets exactly, object kind by object
kind, would score about this on those objects: a ceiling set by the targets themselves, which
calibration on ToolWeb cannot pass. Objects with no such category (pliers, scissors, a
screwdriver, a scraper) are left out. The dev labels are read, never tuned on.

    python benchmarks/label_agreement.py --out benchmarks/results/label_agreement.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit  # noqa: E402
from sims_calibration import reference, targets  # noqa: E402

import ptool_jax as pt  # noqa: E402
from sims_mjx import TASK_NAMES  # noqa: E402

#: dev object -> the ToolWeb categories (the name before ``_<n>_3dwh``) of the same kind
KINDS: dict[str, tuple[str, ...]] = {
    "kitchenknife": ("kitchenknife",), "fryingpan": ("fyingpan",), "hammer": ("hammer",),
    "rollingpin": ("rollingpin",), "woodenspatula": ("spatula",),
    "teaspoon": ("spoon", "tablespoon"), "servingspoon": ("spoon", "tablespoon"),
    "ricespoon": ("spoon", "tablespoon"), "smallwoodenspoon": ("spoon", "tablespoon"),
}
DEV_SETS = ("toolartec_dev", "toolkinect")


def dev_labels(data: Path, task: str) -> dict[str, int]:
    """``object -> label`` over both dev sets (the kinect scans inherit the artec labels)."""
    out: dict[str, int] = {}
    for s in DEV_SETS:
        for r in pt.load_labels(data / s / f"labels_{task}.csv"):
            obj = str(r["name"]).rsplit("_", 1)[0]
            if r.get("score") is not None:
                if obj in out and out[obj] != int(r["score"]):
                    raise ValueError(f"{obj}: labels {out[obj]} and {r['score']} for {task} in the dev sets")
                out[obj] = int(r["score"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args()
    _, names, tool_ref, data = reference()
    category = np.array([n.rsplit("_", 2)[0].lower() for n in names])
    res: dict = {"benchmark": "label_agreement", "kinds": {k: list(v) for k, v in KINDS.items()}, "tasks": {}}
    for task in TASK_NAMES:
        target, source = targets(task, names, tool_ref, data)
        labels = dev_labels(data, task)
        rows, dev, ceil = {}, [], []
        for obj, kinds in KINDS.items():
            if obj not in labels:
                continue
            t = target[np.isin(category, kinds) & (target > 0)]
            if not len(t):
                continue
            med = int(np.round(np.median(t)))
            rows[obj] = {"dev_label": labels[obj], "toolweb_targets": np.sort(t).tolist(), "median": med}
            dev.append(labels[obj])
            ceil.append(med)
        dev, ceil = np.array(dev), np.array(ceil)
        res["tasks"][task] = {
            "toolweb_target": source, "objects": rows, "n_objects": int(len(dev)),
            "metric1": float(np.mean(1.0 - (ceil - dev) ** 2 / 9.0)),
            "accuracy": float(np.mean(ceil == dev)),
            "constant_2_metric1": float(np.mean(1.0 - (2 - dev) ** 2 / 9.0)),
        }
    emit(res, args.out)


if __name__ == "__main__":
    main()
