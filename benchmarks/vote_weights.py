"""The vote's weights, judged on ToolWeb: accuracy and rank correlation per task weight (JSON).

Why: projection picks, among thousands of candidate p-tools, the one with the highest
``w_fit * (1 - fit_n) + w_task * task_n``. The larger the task weight, the more the
argmax favours candidates whose task output is high because the GP extrapolates, not
because the tool is good. This benchmark projects every ToolWeb mesh once (its vertices
as an unsegmented cloud, the authors' masses, :func:`project.score_candidates` with the
defaults: 20 seeds, seed 0), keeps every candidate's fit score and features, and then
replays the vote for each task weight (``w_fit = 1``): per task, the accuracy and balanced
accuracy of the shipped task function's categories against the ToolWeb targets (human
labels for hammering, lifting and scooping; for rolling and cutting the categories the
authors' Gazebo outputs imply with the original thresholds, as in ``sims_calibration.py``)
and the Spearman correlation of the winning candidate's raw output with the targets; and,
for each task weight against the default one, the mean-over-tasks differences of both with
95% intervals from a paired bootstrap over the tools (:func:`paired_bootstrap`).

ToolWeb only: the test scans are never used. The candidates are cached per mesh under
``--cache`` (fit scores and features: task outputs are recomputed from the features with
the current task functions, so a retrained model needs no new projection; keyed by
``_baseline.code_version(models=False)``, so candidates of other code are recomputed).

    python benchmarks/vote_weights.py --cache /tmp/ptool_votes
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import code_version, emit, log  # noqa: E402
from projection_calibration import toolweb_meshes  # noqa: E402
from sims_calibration import reference, targets  # noqa: E402

import ptool_jax as pt  # noqa: E402
from project import DEFAULT_WEIGHTS, TASK_NAMES, resolve_task_function, score_candidates, vote, voted_on  # noqa: E402
from project import _metrics as metrics  # noqa: E402
from project._project import _task_scores, _voted_on  # noqa: E402

TASK_WEIGHTS = tuple(sorted({0.0, 0.1, 0.25, 0.35, 0.5, 0.75, 1.0, 2.0, DEFAULT_WEIGHTS[1]}))


def candidates(path: Path, mass: float, cache: Path, n_seeds: int,
               fit_config: pt.FitConfig = pt.FitConfig(), seed: int = 0) -> dict[str, np.ndarray]:
    """``{"fit": (K,), "features": (K, 31), "action_cap": (K,)}`` of one mesh (projection
    ``seed``), from the cache when its key matches."""
    settings = {"file": path.name, "mass": mass, "n_seeds": n_seeds, "seed": seed, "ptool": code_version(models=False),
                "fit_config": repr(fit_config)}
    key = hashlib.sha256(json.dumps(settings).encode()).hexdigest()[:16]
    f = cache / f"{path.stem}.npz"
    if f.is_file():
        d = np.load(f)
        if str(d["key"]) == key:
            return {"fit": d["fit"], "features": d["features"], "action_cap": d["action_cap"]}
    s = score_candidates(path, [TASK_NAMES[0]], mass, n_seeds=n_seeds, fit_config=fit_config, seed=seed)
    tmp = cache / f"{path.stem}.tmp.npz"
    np.savez_compressed(tmp, key=key, fit=s.fit, features=s.features, action_cap=s.action_cap)
    os.replace(tmp, f)
    return {"fit": s.fit, "features": s.features, "action_cap": s.action_cap}


def task_scores(name: str, tf, c: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(raw (K,), voted on (K,) bool)`` of one tool's cached candidates :func:`candidates`
    for a task, as projection votes (``project.voted_on``: the cavity rule included)."""
    raw, inside = _task_scores(name, tf, c["features"])
    return raw, voted_on(name, inside, c["action_cap"])


def toolweb_tools(limit: int | None = None) -> tuple[list[str], np.ndarray, Path, list, np.ndarray, list[int]]:
    """``(names, tool_ref, data, meshes, masses, use)``: the reference tool names and p-tool ->
    tool index (:func:`sims_calibration.reference`), the data folder, each tool's mesh path (or
    None), the authors' masses (kg) and the indices of the tools with a mesh (the first ``limit``)."""
    import scipy.io

    _, names, tool_ref, data = reference()
    masses = np.ravel(scipy.io.loadmat(str(data / "toolweb/reference/extracted_ptools_22-Nov-2017.mat"))
                      ["tool_masses"]).astype(float)
    meshes = toolweb_meshes(names, data)
    use = [i for i, p in enumerate(meshes) if p is not None][:limit]
    return names, tool_ref, data, meshes, masses, use


def toolweb_candidates(cache: Path, n_seeds: int, fit_config: pt.FitConfig = pt.FitConfig(),
                       limit: int | None = None) -> tuple[list[str], np.ndarray, Path, list[int], dict]:
    """``(names, tool_ref, data, use, cands)``: :func:`toolweb_tools` and :func:`candidates` of
    each tool with a mesh (the authors' masses), projected once and cached under ``cache``."""
    cache.mkdir(parents=True, exist_ok=True)
    names, tool_ref, data, meshes, masses, use = toolweb_tools(limit)
    log(f"candidates of {len(use)} ToolWeb meshes, {n_seeds} seeds")
    cands = {}
    for n, i in enumerate(use):
        cands[i] = candidates(meshes[i], float(masses[i]), cache, n_seeds, fit_config)
        if n % 10 == 0:
            log(f"  {n + 1}/{len(use)} {meshes[i].stem}: {len(cands[i]['fit'])} candidates")
    return names, tool_ref, data, use, cands


def winner_index(fit: np.ndarray, raw: np.ndarray, inside: np.ndarray, w_task: float) -> int:
    """Index of the vote's winner among the in-domain candidates (all if none is)."""
    keep = np.nonzero(_voted_on(inside))[0]
    return int(keep[np.argmax(vote(fit[keep], raw[keep], (1.0, w_task)))])


def winner(fit: np.ndarray, raw: np.ndarray, inside: np.ndarray, w_task: float) -> float:
    """Raw output of the vote's winner among the in-domain candidates (all if none is)."""
    return float(raw[winner_index(fit, raw, inside, w_task)])


def replay(cands: dict, scored: dict, use: list[int], w_task: float, tf) -> tuple[np.ndarray, np.ndarray]:
    """``(raw (n,), category (n,))`` of the vote's winner of each tool in ``use`` at task
    weight ``w_task`` (fit 1), from its candidates and their :func:`task_scores` ``scored``."""
    raw = np.array([winner(cands[i]["fit"], *scored[i], w_task) for i in use])
    return raw, np.asarray([tf.category(x) for x in raw])


def paired_bootstrap(metric, a: dict, b: dict, truth: dict, n_draws: int, seed: int = 0) -> dict:
    """Mean over tasks of ``metric(b) - metric(a)`` with a 95% interval.

    Args:
      metric: ``(values (n,), truth (n,)) -> float | None`` (None counts as 0).
      a, b, truth: task -> ``(n_task,)`` arrays over the same tools.
      n_draws: bootstrap draws; each resamples every task's tools with replacement, the
        same tools for ``a`` and ``b``.
    Returns:
      ``{"difference", "ci95": [lo, hi], "draws"}``.
    """
    rng = np.random.default_rng(seed)

    def mean_diff(idx):
        return float(np.mean([(metric(b[k][i], truth[k][i]) or 0.0) - (metric(a[k][i], truth[k][i]) or 0.0)
                              for k, i in idx.items()]))

    full = mean_diff({k: np.arange(len(truth[k])) for k in truth})
    draws = [mean_diff({k: rng.integers(0, len(truth[k]), len(truth[k])) for k in truth}) for _ in range(n_draws)]
    return {"difference": full, "ci95": [float(np.percentile(draws, 2.5)), float(np.percentile(draws, 97.5))],
            "draws": n_draws}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", default="/tmp/ptool_votes", help="folder of the per-mesh candidates")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--limit", type=int, default=None, help="only the first N meshes (smoke test)")
    ap.add_argument("--partial-view", action="store_true", help="fit the seeded clouds with pt.PARTIAL_VIEW")
    ap.add_argument("--draws", type=int, default=2000, help="bootstrap draws of the comparison with the default")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "vote_weights.json"))
    args = ap.parse_args()
    t0 = time.perf_counter()
    names, tool_ref, data, use, cands = toolweb_candidates(
        Path(args.cache), args.seeds, pt.PARTIAL_VIEW if args.partial_view else pt.FitConfig(), args.limit)
    out = {"n_tools": len(use), "n_seeds": args.seeds, "default_weights": list(DEFAULT_WEIGHTS),
           "fit_config": "PARTIAL_VIEW" if args.partial_view else "FitConfig()",
           "seconds_candidates": time.perf_counter() - t0, "task_weights": list(TASK_WEIGHTS), "tasks": {}}
    raw, cat, truth = {}, {}, {}  # (weight ->) task -> (n_task,) winners' outputs, categories, targets
    for task in TASK_NAMES:
        name, tf = resolve_task_function(task)
        target, source = targets(task, names, tool_ref, data)
        t = target[use]
        ok = t > 0
        scored = {i: task_scores(name, tf, c) for i, c in cands.items()}
        rows = {}
        truth[task] = t[ok]
        for w in TASK_WEIGHTS:
            s, pred = (x[ok] for x in replay(cands, scored, use, w, tf))
            raw.setdefault(w, {})[task], cat.setdefault(w, {})[task] = s, pred
            rows[str(w)] = {"accuracy": metrics.accuracy(pred, t[ok]),
                            "balanced_accuracy": metrics.balanced_accuracy(pred, t[ok]),
                            "spearman": metrics.spearman(s, t[ok]),
                            "predicted_counts": [int(np.sum(pred == c)) for c in range(1, 5)]}
        out["tasks"][task] = {"target": source, "n_tools": int(ok.sum()),
                              "target_counts": [int(np.sum(t[ok] == c)) for c in range(1, 5)],
                              "thresholds": [float(x) for x in tf.thresholds], "by_task_weight": rows}
    out["mean_over_tasks"] = {
        str(w): {m: float(np.nanmean([np.nan if v is None else v for v in
                                      (out["tasks"][k]["by_task_weight"][str(w)][m] for k in TASK_NAMES)]))
                 for m in ("accuracy", "balanced_accuracy", "spearman")} for w in TASK_WEIGHTS}
    w0 = DEFAULT_WEIGHTS[1]
    out["vs_default_task_weight"] = {
        "default": w0, "note": "mean over tasks of (this weight - the default), paired bootstrap over the tools",
        "by_task_weight": {str(w): {"spearman": paired_bootstrap(metrics.spearman, raw[w0], raw[w], truth, args.draws),
                                    "accuracy": paired_bootstrap(metrics.accuracy, cat[w0], cat[w], truth, args.draws)}
                           for w in TASK_WEIGHTS if w != w0}}
    emit(out, args.out)


if __name__ == "__main__":
    main()
