"""``ptool train``: train task functions (parsing, calling :func:`train_task`, printing, plotting).

Wire into the ``ptool`` parser with ``add_train_parser(subparsers)``; it sets
``func=run_train``. ``run_train(args) -> int``: 0 ok, 2 bad input, 1 unavailable
(data or simulator missing).
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

import numpy as np

from ._train import OUTPUTS

__all__ = ["add_train_parser", "run_train", "plot_training"]

_TASKS = ("hammering_nail", "lifting_pancake", "rolling_dough", "cutting_lasagna", "scooping_grains")


def _fill(text: str) -> str:
    return textwrap.fill(text, 79)


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``train`` command to an ``argparse`` subparsers object; returns its parser."""
    fmt = argparse.RawDescriptionHelpFormatter
    t = subparsers.add_parser(
        "train", formatter_class=fmt, help="train task functions (GPs from labelled p-tools)",
        description=_fill(
            "Train the task function of a task: an exact Gaussian process (squared-exponential ARD kernel) from "
            "the 31-number p-tool input to the task's real-valued output, with dimension elimination (inputs "
            "spanning less than one lengthscale are dropped) and, for simulation labels, the paper's balancing. "
            "25% of the labelled p-tools are held out: prints the holdout RMSE, the category accuracy (and that "
            "of always predicting the most common category) and the kept inputs with their importances "
            "(range / lengthscale). Writes OUT/<task>.npz (load it with TaskFunction.load) and "
            "OUT/<task>_training.png. Reruns resume from OUT/checkpoints/."),
        epilog="examples:\n"
               "  ptool train --task cutting_lasagna --labels gazebo      the authors' Gazebo outputs\n"
               "  ptool train --task all --labels gazebo --out models     four tasks (no Gazebo hammering)\n"
               "  ptool train --task hammering_nail --labels sim           simulate, balance, train\n"
               "  ptool train --task scooping_grains --labels sim --output log1p --no-balance\n"
               "                                                          grain counts on a log scale\n",
    )
    t.add_argument("--task", required=True, choices=_TASKS + ("all",), metavar="TASK",
                   help=f"one of {', '.join(_TASKS)}, or all")
    t.add_argument("--labels", choices=("sim", "gazebo"), default="sim",
                   help="label source: sim (ptool's simulations, default) or gazebo (the authors' outputs, "
                        "four tasks)")
    t.add_argument("--out", metavar="DIR", default="task_functions",
                   help="output folder for the models, plots and checkpoints (default ./task_functions)")
    t.add_argument("--no-balance", action="store_true", help="skip balancing (sim labels)")
    t.add_argument("--n-balanced", type=int, default=5000, metavar="N",
                   help="p-tools drawn by balancing (default 5000)")
    t.add_argument("--output", choices=tuple(OUTPUTS), default="raw",
                   help="train on the task's output (raw, default) or on log(1 + output) (log1p: counts such as "
                        "scooping's grains; the thresholds and the model's predictions are then on that scale)")
    t.add_argument("--seed", type=int, default=0, help="random seed (holdout split, subsets; default 0)")
    t.add_argument("--quiet", action="store_true", help="no progress messages")
    t.set_defaults(func=run_train)
    return t


def plot_training(result, path: str | Path, first_importance: np.ndarray | None = None) -> Path:
    """PNG: importances (range / lengthscale, log scale) and predicted vs true on the holdout."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from ._task_function import FEATURE_NAMES

    tf = result.task_function
    fig = Figure(figsize=(12, 4.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, width_ratios=[1.6, 1])
    x = np.arange(len(FEATURE_NAMES))
    if first_importance is not None:
        ax1.bar(x, np.maximum(first_importance, 1e-3), color="0.8", label="first fit (all inputs)")
    final = np.full(len(FEATURE_NAMES), np.nan)
    final[result.kept] = result.importance
    ax1.bar(x, np.where(np.isfinite(final), np.maximum(final, 1e-3), 0), width=0.5, color="tab:blue",
            label="final fit (kept)")
    ax1.axhline(1.0, color="tab:red", lw=1, ls="--", label="threshold 1")
    ax1.set_yscale("log")
    ax1.set_xticks(x, FEATURE_NAMES, rotation=90, fontsize=7)
    ax1.set_ylabel("importance = range / lengthscale")
    ax1.set_title(f"{tf.task}: {len(result.kept)} of {len(FEATURE_NAMES)} inputs kept")
    ax1.legend(fontsize=8)
    yt, yp = result.holdout_true, result.holdout_pred
    ax2.scatter(yt, yp, s=8, alpha=0.5)
    lo, hi = float(np.min([yt.min(), yp.min()])), float(np.max([yt.max(), yp.max()]))
    ax2.plot([lo, hi], [lo, hi], color="k", lw=0.8)
    for th in tf.thresholds:
        ax2.axvline(th, color="0.6", lw=0.6, ls=":")
        ax2.axhline(th, color="0.6", lw=0.6, ls=":")
    ax2.set_xlabel("true output (holdout)")
    ax2.set_ylabel("predicted output")
    ax2.set_title(f"RMSE {result.holdout_rmse:.3g}, category accuracy {result.holdout_accuracy:.2f} "
                  f"(constant {result.baseline_accuracy:.2f})", fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def _print_result(r) -> None:
    tf = r.task_function
    h = tf.metadata.get("holdout", {})
    scale = "" if tf.output == "raw" else f", trained on {OUTPUTS.get(tf.output, tf.output)}"
    print(f"{tf.task} ({tf.metadata.get('label_source')} labels{scale}): {r.n_train} training p-tools, "
          f"{r.n_holdout} held out, {r.n_failed} failed (dropped)")
    print(f"  holdout RMSE        {r.holdout_rmse:.4g}   (predicting the training mean: {r.baseline_rmse:.4g})")
    print(f"  category accuracy   {r.holdout_accuracy:.3f}   (constant category {h.get('baseline_category')}: "
          f"{r.baseline_accuracy:.3f}); balanced accuracy {h.get('balanced_accuracy', float('nan')):.3f}")
    print(f"  kept inputs ({len(r.kept)}), importance = range / lengthscale:")
    order = np.argsort(-r.importance)
    for i in order:
        print(f"    {r.kept_names[i]:<14s} {r.importance[i]:8.2f}")
    print(f"  time {r.timings['total']:.1f} s; model {r.path}")


def run_train(args: argparse.Namespace) -> int:
    """Run ``ptool train`` from parsed ``args``; returns the exit code."""
    from ._dataset import GAZEBO_TASKS
    from ._train import train_task

    tasks = list(_TASKS) if args.task == "all" else [args.task]
    if args.labels == "gazebo":
        skipped = [t for t in tasks if t not in GAZEBO_TASKS]
        if skipped and args.task != "all":
            print(f"ptool train: error: no Gazebo outputs for {skipped[0]} (use --labels sim)", file=sys.stderr)
            return 2
        if skipped:
            print(f"ptool train: note: skipping {', '.join(skipped)} (no Gazebo outputs)", file=sys.stderr)
        tasks = [t for t in tasks if t in GAZEBO_TASKS]
    if args.n_balanced < 4:
        print("ptool train: error: --n-balanced must be at least 4", file=sys.stderr)
        return 2
    out = Path(args.out)
    for task in tasks:
        try:
            r = train_task(task, args.labels, out_dir=out, balance=False if args.no_balance else None,
                           n_balanced=args.n_balanced, seed=args.seed, output=args.output, progress=not args.quiet)
        except FileNotFoundError as e:
            print(f"ptool train: error: {e}", file=sys.stderr)
            return 1
        except ImportError as e:
            print(f"ptool train: error: the simulator is unavailable ({e}); try --labels gazebo", file=sys.stderr)
            return 1
        hist = r.history
        first = None
        if hist:
            first = np.zeros(len(r.task_function.metadata["inputs"]))
            first[np.asarray(hist[0]["kept"], int)] = hist[0]["importance"]
        png = plot_training(r, out / f"{task}_training.png", first)
        _print_result(r)
        print(f"  plot {png}")
    return 0
