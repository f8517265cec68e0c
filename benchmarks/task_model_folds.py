"""A Gazebo-trained task model against the shipped one under projection, cross-validated by tool (JSON).

For rolling and cutting the ToolWeb targets are the categories of each tool's best Gazebo
output (TASKS.md, Calibration), so a model trained on those Gazebo outputs, with thresholds
calibrated on the same tools, has seen its own targets. This benchmark splits the ToolWeb
tools with a target into ``--folds`` folds (seeded); for each fold it trains the Gazebo model
on the reference p-tools of the *other* tools only (``train_task`` with their Gazebo outputs,
failures dropped, the shipped settings), calibrates its thresholds, and the shipped model's,
on those other tools the shipped way (each tool's best predicted output over ptool's own
extracted p-tools, ``train.calibrate_thresholds``), and replays projection's vote on the
held-out fold's tools (``cavity_rule.winner_output``: defaults, 20 seeds, candidates cached
under ``--cache`` as ``cavity_rule.py`` does). The held-out categories of all folds are
pooled: accuracy, balanced accuracy, Metric 1 and Spearman against the targets, with a
paired bootstrap over the tools. ToolWeb only.

``--folds`` and ``--seeds`` repeat it over splits (every combination; default 2 and 5 folds,
seeds 0, 1, 2), since one split of about 100 tools moves the figures by several hundredths.

    python benchmarks/task_model_folds.py --task cutting_lasagna --cache /tmp/ptool_cavity_rule \\
        --out benchmarks/results/task_model_folds_cutting_lasagna.json
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit, log  # noqa: E402
from cavity_rule import MEASURES, N_SEEDS, measures, winner_output  # noqa: E402
from sims_calibration import targets  # noqa: E402
from sim_task_function import lookup_labeller  # noqa: E402
from task_function_calibration import our_ptools  # noqa: E402
from vote_weights import candidates, paired_bootstrap, toolweb_tools  # noqa: E402

from project import DEFAULT_WEIGHTS  # noqa: E402
from project import _metrics as metrics  # noqa: E402
from train import (GAZEBO_TASKS, GAZEBO_THRESHOLDS, TaskFunction, calibrate_thresholds, gazebo_set,  # noqa: E402
                   train_task)
from train._task_function import categorise  # noqa: E402


def gazebo_model(task: str, vectors: np.ndarray, outputs: np.ndarray, failed: np.ndarray, seed: int):
    """A task function trained on the given reference p-tools' Gazebo outputs (shipped settings)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = train_task(task, "sim", labeller=lookup_labeller(vectors, outputs, failed), vectors=vectors,
                       balance=False, seed=seed, thresholds=GAZEBO_THRESHOLDS[task],
                       progress=False)  # thresholds replaced by calibration below
    return r.task_function


def cross_validate(task: str, n_folds: int, seed: int, tools: np.ndarray, target: np.ndarray, tool_ref: np.ndarray,
                   n_names: int, cands: dict, Vo: np.ndarray, tool_o: np.ndarray, gz, draws: int) -> dict:
    """One split of ``tools`` into ``n_folds`` folds (``seed``): the pooled held-out measures."""
    fold = np.random.default_rng(seed).permutation(len(tools)) % n_folds
    shipped = TaskFunction.load(task)
    cat = {"shipped": np.zeros(len(tools), int), "gazebo": np.zeros(len(tools), int)}
    raw = {k: np.zeros(len(tools)) for k in cat}
    folds_out = []
    for f in range(n_folds):
        test, train_tools = tools[fold == f], tools[fold != f]
        on_train = np.isin(tool_ref, train_tools)
        gm = gazebo_model(task, gz.vectors[on_train], gz.outputs[on_train], gz.failed[on_train], seed)
        t_train = np.where(np.isin(np.arange(n_names), train_tools), target, 0)  # 0: not used
        info = {"n_test": int(len(test)), "n_train_tools": int(len(train_tools)),
                "n_train_ptools": int(on_train.sum()), "kept": [str(n) for n in gm.metadata["kept_names"]]}
        for name, tf in (("shipped", copy.copy(shipped)), ("gazebo", gm)):
            thr, acc, _ = calibrate_thresholds(tf, Vo, tool_o, t_train)
            tf.thresholds = np.asarray(thr, np.float64)
            info[name] = {"thresholds": list(thr), "train_tool_accuracy": acc}
            r = np.array([winner_output(task, tf, cands[int(i)], False) for i in test])
            raw[name][fold == f], cat[name][fold == f] = r, categorise(r, tf.thresholds)
        folds_out.append(info)
    truth = target[tools]
    out = {"folds": n_folds, "seed": seed, "per_fold": folds_out,
           "configs": {k: measures(raw[k], cat[k], truth) for k in cat}}
    out["configs"]["gazebo"]["vs_shipped"] = {
        m: paired_bootstrap(getattr(metrics, m), {task: cat["shipped"]}, {task: cat["gazebo"]}, {task: truth}, draws)
        for m in MEASURES}
    log(f"{n_folds} folds, seed {seed}:")
    for k, v in out["configs"].items():
        log(f"  {k:8s} " + " ".join(f"{m} {v[m]:.3f}" for m in MEASURES) + f" spearman {v['spearman']:.3f}"
            f" called {v['called']}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="cutting_lasagna", choices=GAZEBO_TASKS)
    ap.add_argument("--folds", type=int, nargs="+", default=[2, 5])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds of the split and the training")
    ap.add_argument("--cache", default="/tmp/ptool_cavity_rule", help="folder of the cached candidates")
    ap.add_argument("--ptools", default="/tmp/ours_ptools.npz", help="cache of our extracted ToolWeb p-tools")
    ap.add_argument("--draws", type=int, default=2000, help="bootstrap draws")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args()
    task, t0 = args.task, time.perf_counter()
    names, tool_ref, data, meshes, masses, use = toolweb_tools()
    target, source = targets(task, names, tool_ref, data)
    tools = np.array([i for i in use if target[i] > 0])
    gz = gazebo_set(task)
    Vo, tool_o = our_ptools(args.ptools, names, masses)
    cache = Path(args.cache) / "toolweb"
    cache.mkdir(parents=True, exist_ok=True)
    log(f"{task}: candidates of {len(tools)} ToolWeb tools")
    cands = {int(i): candidates(meshes[i], float(masses[i]), cache, N_SEEDS) for i in tools}
    runs = [cross_validate(task, k, s, tools, target, tool_ref, len(names), cands, Vo, tool_o, gz, args.draws)
            for k in args.folds for s in args.seeds]
    emit({"benchmark": "task_model_folds", "task": task, "target": source, "weights": list(DEFAULT_WEIGHTS),
          "n_tools": int(len(tools)), "runs": runs, "seconds": time.perf_counter() - t0}, args.out)


if __name__ == "__main__":
    main()
