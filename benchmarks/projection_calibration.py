"""Category thresholds for projection, calibrated by projecting the ToolWeb meshes (JSON).

Why: a tool's projected score is the raw output of the candidate that wins the vote among
thousands of seeded p-tools, while ``task_function_calibration.py`` calibrates on the best
of the ~10 p-tools of ptool's extraction of each segmented mesh. The maximum over many
more candidates is larger, so those thresholds call almost every tool a 4 under projection
(rolling: 8 of 10 dev tools predicted 4, true 1). Here the statistic is the one the user
gets: every ToolWeb mesh (its vertices as an unsegmented cloud, the authors' masses) is
assessed by :func:`project.project_dataset` with the default settings, and per task the
three thresholds are fitted to the tools' target categories (human labels for hammering,
lifting and scooping; for rolling and cutting the categories the authors' Gazebo outputs
imply with the original thresholds, as in ``sims_calibration.py``).

ToolWeb only: the test scans are never used. ``--write`` stores the thresholds (and how
they were obtained) in ``train/models/<task>.npz``. The projection results are cached per
mesh under ``--cache`` and reused when settings match, so an interrupted run resumes.

    python benchmarks/projection_calibration.py --cache /tmp/projcal --write
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit, log  # noqa: E402
from sims_calibration import reference, targets  # noqa: E402

import ptool_jax as pt  # noqa: E402
from project import _metrics as metrics, project_dataset  # noqa: E402
from sims_mjx import TASK_NAMES  # noqa: E402
from sims_mjx._calibration import OBJECTIVES, fit_thresholds  # noqa: E402
from sims_mjx._simulate import categorize  # noqa: E402
from train import TaskFunction  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "train" / "models"


def toolweb_meshes(names: list[str], data: Path) -> list[Path | None]:
    """The mesh file of each reference tool name (names differ in case), None if absent."""
    files = sorted((data / "toolweb" / "meshes").glob("*.ply"))
    stems = [f.name for f in files]
    out = []
    for n in names:
        hit = pt.match_label_name(n, stems)
        out.append(files[stems.index(hit)] if hit is not None else None)
    return out


def report(score: np.ndarray, target: np.ndarray, thr) -> dict:
    ok = np.isfinite(score) & (target > 0)
    pred = categorize(score[ok], thr)
    t = target[ok]
    return {"accuracy": metrics.accuracy(pred, t), "balanced_accuracy": metrics.balanced_accuracy(pred, t),
            "metric1": metrics.metric1(pred, t), "confusion": metrics.confusion_matrix(pred, t).tolist(),
            "predicted_counts": [int(np.sum(pred == c)) for c in range(1, 5)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", default="/tmp/ptool_projcal", help="folder of the per-mesh projection results")
    ap.add_argument("--tasks", default=",".join(TASK_NAMES))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--limit", type=int, default=None, help="only the first N meshes (smoke test)")
    ap.add_argument("--objective", default="accuracy", choices=OBJECTIVES)
    ap.add_argument("--write", action="store_true", help="store the thresholds in train/models/<task>.npz")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "projection_calibration.json"))
    args = ap.parse_args()
    tasks = args.tasks.split(",")
    _, names, tool_ref, data = reference()
    import scipy.io

    m = scipy.io.loadmat(str(data / "toolweb/reference/extracted_ptools_22-Nov-2017.mat"))
    masses = np.ravel(m["tool_masses"]).astype(float)
    meshes = toolweb_meshes(names, data)
    use = [i for i, p in enumerate(meshes) if p is not None][: args.limit]
    log(f"projecting {len(use)} ToolWeb meshes for {len(tasks)} tasks, {args.seeds} seeds")
    t0 = time.perf_counter()
    res = project_dataset([meshes[i] for i in use], tasks, [masses[i] for i in use], args.cache,
                          n_seeds=args.seeds)
    seconds = time.perf_counter() - t0
    out = {"n_tools": len(use), "n_seeds": args.seeds, "objective": args.objective, "seconds": seconds,
           "tasks": {}}
    for task in tasks:
        target, source = targets(task, names, tool_ref, data)
        score = np.full(len(names), np.nan)
        for i in use:
            score[i] = res[meshes[i].stem]["tasks"][task]["score"]
        tf = TaskFunction.load(task)
        old = tuple(float(x) for x in tf.thresholds)
        thr, val = fit_thresholds(score, target, objective=args.objective)
        ok = np.isfinite(score) & (target > 0)
        t = target[ok]
        const = {c: metrics.accuracy(np.full(len(t), c), t) for c in range(1, 5)}
        out["tasks"][task] = {
            "target": source, "n_tools": int(ok.sum()), "thresholds": list(thr), "objective_value": val,
            "calibrated": report(score, target, thr), "previous_thresholds": list(old),
            "previous": report(score, target, old), "constant_accuracy": max(const.values()),
            "target_counts": [int(np.sum(t == c)) for c in range(1, 5)],
            "spearman": metrics.spearman(score[ok], t),  # threshold-free: does the score rank the tools?
            "score_quantiles": np.nanquantile(score[ok], [0.1, 0.5, 0.9]).tolist()}
        if args.write:
            tf.thresholds = np.asarray(thr, np.float64)
            tf.metadata["threshold_calibration"] = {
                "date": datetime.date.today().isoformat(), "target": source, "objective": args.objective,
                "value": val, "n_tools": int(ok.sum()), "previous_thresholds": list(old),
                "how": f"benchmarks/projection_calibration.py: the projected score (project(), {args.seeds} "
                       "seeds, random mode, weights 1/1) of each ToolWeb mesh's unsegmented vertices"}
            tf.save(MODELS / f"{task}.npz")
    emit(out, args.out)


if __name__ == "__main__":
    main()
