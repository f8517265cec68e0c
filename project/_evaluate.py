"""Evaluate projection on a labelled dataset: the paper's tables and the metrics that make them readable."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ._dataset import project_dataset
from ._defaults import DEFAULT_WEIGHTS
from ._metrics import constant_baselines, random_baseline, task_metrics
from ._project import task_seconds
from ._task_functions import TASK_NAMES

__all__ = ["find_labelled_tools", "evaluate", "PAPER_METRIC1"]

#: The paper's Metric 1 per task on ToolArtec (20 seeds, equal weights), for the report.
PAPER_METRIC1 = {"hammering_nail": 0.94, "lifting_pancake": 0.88, "rolling_dough": 0.93, "cutting_lasagna": 0.86,
                 "scooping_grains": 0.92}

_CLOUD_EXTS = (".ply", ".pcd", ".obj", ".xyz", ".off", ".stl")


def find_labelled_tools(dataset_dir: str | os.PathLike, labels_dir: str | os.PathLike | None = None,
                        tasks: Sequence[str] | None = None) -> tuple[list[str], dict[str, Path], dict[str, float],
                                                                     dict[str, dict[str, int]]]:
    """Tasks with a ``labels_<task>.csv``, the cloud file, mass and labels of each tool.

    Returns ``(tasks, files {tool: path}, masses {tool: kg}, labels {task: {tool: category}})``.
    Raises ValueError / FileNotFoundError naming what is missing.
    """
    from ptool_jax import load_labels

    root = Path(dataset_dir)
    lab_dir = Path(labels_dir) if labels_dir is not None else root
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such dataset directory")
    cloud_dir = root / "clouds" if (root / "clouds").is_dir() else root
    files = {p.stem: p for p in sorted(cloud_dir.iterdir()) if p.suffix.lower() in _CLOUD_EXTS}
    wanted = list(TASK_NAMES) if tasks is None else list(tasks)
    for t in wanted:
        if t not in TASK_NAMES:
            raise ValueError(f"unknown task {t!r}; valid tasks: {', '.join(TASK_NAMES)}")
    found, masses, labels = [], {}, {}
    for t in wanted:
        f = lab_dir / f"labels_{t}.csv"
        if not f.is_file():
            continue
        found.append(t)
        labels[t] = {}
        for row in load_labels(f):
            name = Path(row["name"]).stem
            if name not in files:
                raise FileNotFoundError(f"{f}: tool {name!r} has no cloud file in {cloud_dir}")
            if row.get("score") is None or row.get("mass_kg") is None:
                raise ValueError(f"{f}: tool {name!r} lacks a score or a mass")
            labels[t][name] = int(row["score"])
            masses.setdefault(name, float(row["mass_kg"]))
    if not found:
        raise FileNotFoundError(f"no labels_<task>.csv for tasks {wanted} in {lab_dir}")
    return found, {n: files[n] for n in masses}, masses, labels


def _pooled(per_task: dict, preds: dict, trues: dict, raws: dict) -> dict:
    p = np.concatenate([preds[t] for t in per_task])
    g = np.concatenate([trues[t] for t in per_task])
    # raw outputs are on each task's own scale: pool their within-task ranks
    from scipy.stats import rankdata

    r = np.concatenate([rankdata(raws[t]) / len(raws[t]) for t in per_task])
    out = task_metrics(p, g, r)
    sp = [m["spearman"] for m in per_task.values() if m["spearman"] is not None]
    out["spearman"] = float(np.mean(sp)) if sp else None  # mean of the per-task correlations
    out["selection_hit"] = float(np.mean([m["selection_hit"] for m in per_task.values()]))  # fraction of tasks
    return out


def evaluate(dataset_dir: str | os.PathLike, labels_dir: str | os.PathLike | None = None,
             tasks: Sequence[str] | None = None, out_dir: str | os.PathLike = "ptool_evaluation", *,
             n_seeds: int = 20, mode: str = "random", weights: tuple[float, float] = DEFAULT_WEIGHTS, seed: int = 0,
             progress: bool = True, plots: bool = True, task_functions: dict | None = None,
             **project_kwargs) -> dict:
    """Project every labelled tool for every labelled task and score the predictions.

    Writes into ``out_dir``: ``results/<tool>.json`` (resumable), ``summary.json``
    (``{"overall", "tasks", "baselines", "settings"}``; per task ``metric1``, ``accuracy``,
    ``balanced_accuracy``, ``spearman``, ``selection_hit``, ``seconds``, confusion ...),
    ``report.md`` (tables, with the paper's numbers) and ``confusion.png``.
    ``task_functions`` maps task names to task-function objects to use instead of the
    shipped ones (e.g. retrained models). Returns the summary dict.
    """
    tasks, files, masses, labels = find_labelled_tools(dataset_dir, labels_dir, tasks)
    out = Path(out_dir)
    tools = sorted(files)
    tfs = [(task_functions or {}).get(t, t) for t in tasks]
    res = project_dataset([files[t] for t in tools], tfs, [masses[t] for t in tools], out / "results",
                          progress=progress, n_seeds=n_seeds, mode=mode, weights=tuple(weights), seed=seed,
                          **project_kwargs)
    per_task, preds, trues, raws, secs = {}, {}, {}, {}, {}
    for t in tasks:
        names = [n for n in tools if n in labels[t]]
        preds[t] = np.array([res[n]["tasks"][t]["category"] for n in names])
        raws[t] = np.array([res[n]["tasks"][t]["score"] for n in names])
        trues[t] = np.array([labels[t][n] for n in names])
        per_task[t] = task_metrics(preds[t], trues[t], raws[t])
        per_task[t]["seconds"] = float(np.mean([task_seconds(res[n]["tasks"][t]["seconds"]) for n in names]))
        per_task[t]["tools"] = {n: {"true": int(g), "predicted": int(p), "score": float(r)}
                                for n, g, p, r in zip(names, trues[t], preds[t], raws[t])}
        secs[t] = per_task[t]["seconds"]
    overall = _pooled(per_task, preds, trues, raws)
    overall["seconds"] = float(np.mean([res[n]["seconds"] for n in tools]))  # per tool, all tasks
    overall["seconds_seed_and_fit"] = float(np.mean([next(iter(res[n]["tasks"].values()))["seconds"]["seed_and_fit"]
                                                     for n in tools]))
    g_all = np.concatenate([trues[t] for t in tasks])
    baselines = {
        "random": {"overall": random_baseline(g_all, seed=seed),
                   **{t: random_baseline(trues[t], seed=seed) for t in tasks}},
        "constant": {"overall": {str(k): v for k, v in constant_baselines(g_all).items()},
                     **{t: {str(k): v for k, v in constant_baselines(trues[t]).items()} for t in tasks}},
    }
    summary = {
        "overall": overall, "tasks": per_task, "baselines": baselines,
        "settings": {"dataset": str(dataset_dir), "tasks": tasks, "n_tools": len(tools), "n_seeds": n_seeds,
                     "mode": mode, "weights": list(weights), "seed": seed,
                     **{k: repr(v) for k, v in project_kwargs.items()}},
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "report.md").write_text(report_markdown(summary))
    if plots:
        plot_confusions(summary, out / "confusion.png")
    return summary


def _f(x, nd: int = 2) -> str:
    return "-" if x is None else (f"{x:.{nd}f}" if isinstance(x, float) else str(x))


def report_markdown(summary: dict) -> str:
    """The evaluation as Markdown tables (ours next to the paper's and the baselines)."""
    s, tasks = summary["settings"], summary["tasks"]
    base = summary["baselines"]
    lines = [f"# Evaluation on `{s['dataset']}`", "",
             f"{s['n_tools']} tools, {s['n_seeds']} seeds, mode {s['mode']}, weights (fit, task) {s['weights']}.", "",
             "| task | Metric 1 | paper (ToolArtec) | accuracy | balanced acc. | Spearman | selection | "
             "random M1 (p<0.05) | const-2 M1 | const best bal. | s/tool |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for t, m in tasks.items():
        c = base["constant"][t]
        lines.append(f"| {t} | {_f(m['metric1'])} | {_f(PAPER_METRIC1.get(t))} | {_f(m['accuracy'])} | "
                     f"{_f(m['balanced_accuracy'])} | {_f(m['spearman'])} | {'yes' if m['selection_hit'] else 'no'} | "
                     f"{_f(base['random'][t]['mean'])} ({_f(base['random'][t]['p05'])}) | {_f(c['2']['metric1'])} | "
                     f"{_f(max(v['balanced_accuracy'] for v in c.values()))} | {_f(m['seconds'])} |")
    o = summary["overall"]
    c = base["constant"]["overall"]
    lines.append(f"| **overall** | {_f(o['metric1'])} | - | {_f(o['accuracy'])} | {_f(o['balanced_accuracy'])} | "
                 f"{_f(o['spearman'])} | {_f(o['selection_hit'])} | {_f(base['random']['overall']['mean'])} "
                 f"({_f(base['random']['overall']['p05'])}) | {_f(c['2']['metric1'])} | "
                 f"{_f(max(v['balanced_accuracy'] for v in c.values()))} | {_f(o['seconds'])} |")
    lines += ["", "Overall accuracy per true category: " + ", ".join(
        f"{k}: {_f(v)}" for k, v in o["per_category_accuracy"].items()) + " (paper: 0.75 / 0.62 / 0.74 / 0.73).", "",
        "Overall Spearman = mean of the per-task correlations; selection = fraction of tasks whose top-ranked tool "
        "is one of the best-labelled.", "", "## Per tool", "",
        "| tool | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks)]
    tools = sorted({n for m in tasks.values() for n in m["tools"]})
    for n in tools:
        cells = []
        for m in tasks.values():
            r = m["tools"].get(n)
            cells.append("-" if r is None else f"{r['predicted']} / {r['true']}")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += ["", "Cells: predicted / true category."]
    return "\n".join(lines) + "\n"


def plot_confusions(summary: dict, path: str | os.PathLike) -> None:
    """One confusion matrix per task plus the pooled one, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = list(summary["tasks"].items()) + [("overall", summary["overall"])]
    fig, axes = plt.subplots(1, len(items), figsize=(2.6 * len(items), 2.9), squeeze=False)
    for ax, (name, m) in zip(axes[0], items):
        cm = np.asarray(m["confusion"])
        ax.imshow(cm, cmap="Blues")
        for i in range(4):
            for j in range(4):
                ax.text(j, i, str(cm[i, j]), ha="center", va="center", fontsize=8,
                        color="white" if cm[i, j] > cm.max() / 2 else "black")
        ax.set_xticks(range(4), range(1, 5))
        ax.set_yticks(range(4), range(1, 5))
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(f"{name.split('_')[0]}\nM1 {m['metric1']:.2f}, bal {m['balanced_accuracy']:.2f}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
