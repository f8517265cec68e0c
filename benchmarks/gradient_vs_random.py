"""Gradient-guided against random-seeded projection at comparable time, judged on ToolWeb (JSON).

Why: the issue asks whether the Lamarckian variant (``mode="gradient"``) beats random
seeding at equal wall time. On the 10 dev scans one tool changing category moves Metric 1 by
0.02-0.03, so the dev-scan ablation (``evaluation_ablations.py``) cannot tell. This benchmark
projects each of the 113 ToolWeb meshes with a mass (its vertices as an unsegmented cloud, the
authors' masses, all five tasks in one :func:`project.project_tasks` call, seed 0) under each
configuration of ``--configs`` (``<mode>_<seeds>[_<steps>[_h<headroom>]]``, e.g. ``random_20``,
``gradient_5``, ``gradient_5_10``: 5 seeds, 10 Adam steps, ``gradient_5_10_hinf``: the task term
uncapped, ``random_20_pv``: the seeded clouds fitted with ``pt.PARTIAL_VIEW``, ``random_20_av``:
with ``pt.ANY_VIEW``; defaults otherwise) and reports per configuration and task the accuracy
and balanced accuracy of the winner's category (with the shipped thresholds, and with thresholds
cross-validated over the tools, :func:`cv_categories`), the Spearman correlation of its raw
output against the ToolWeb targets (as ``vote_weights.py``), the seconds per tool (all five
tasks, the first mesh's compilations left out), and against the first configuration the
mean-over-tasks differences with 95% intervals from a paired bootstrap over the tools.

ToolWeb only: the test scans are never used. Each mesh's results are cached per
configuration under ``--cache`` (JSON; resumable: an interrupted run continues where it
stopped; keyed by ``_baseline.code_version()``, so a result of other code is recomputed).

    python benchmarks/gradient_vs_random.py   # random_20,gradient_10_5,gradient_10_5_hinf,gradient_5_10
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
from sims_calibration import targets  # noqa: E402
from vote_weights import paired_bootstrap, toolweb_tools  # noqa: E402

import ptool_jax as pt  # noqa: E402
from project import TASK_NAMES, project_tasks  # noqa: E402
from project import _metrics as metrics  # noqa: E402
from project._gradient import GradientConfig  # noqa: E402
from project._project import task_seconds  # noqa: E402
from sims_mjx._calibration import fit_thresholds  # noqa: E402
from sims_mjx._simulate import categorize  # noqa: E402


#: reported metric -> (its ``project._metrics`` function, what it scores: ``"cat"`` the
#: categories under the shipped thresholds, ``"raw"`` the raw outputs (threshold-free), ``"cv"``
#: the categories under cross-validated thresholds, :func:`cv_categories`)
METRICS = {"accuracy": ("accuracy", "cat"), "balanced_accuracy": ("balanced_accuracy", "cat"),
           "spearman": ("spearman", "raw"), "cv_accuracy": ("accuracy", "cv"),
           "cv_balanced_accuracy": ("balanced_accuracy", "cv")}


#: a configuration's trailing suffix -> the fit of its seeded clouds (none: the defaults)
FIT_SUFFIXES = {"pv": "partial_view", "av": "any_view"}
FITS = {"defaults": pt.FitConfig(), "partial_view": pt.PARTIAL_VIEW, "any_view": pt.ANY_VIEW}


def parse_config(name: str) -> dict:
    """``"gradient_5_10_h0.5"`` -> ``{"mode": "gradient", "n_seeds": 5, "steps": 10, "headroom": 0.5,
    "partial_view": False, "fit": "defaults"}`` (steps or headroom None: the default; ``hinf``: no
    cap on the task term; a trailing ``_pv`` or ``_av``: the seeded clouds fitted with
    ``pt.PARTIAL_VIEW`` or ``pt.ANY_VIEW``, :data:`FIT_SUFFIXES`)."""
    parts = name.split("_")
    bad = SystemExit(f"bad configuration {name!r}: want <random|gradient>_<seeds>[_<steps>[_h<headroom>]][_pv|_av]")
    fit = FIT_SUFFIXES.get(parts[-1], "defaults") if len(parts) > 2 else "defaults"
    parts = parts[:-1] if fit != "defaults" else parts
    if parts[0] not in ("random", "gradient") or len(parts) not in (2, 3, 4):
        raise bad
    if len(parts) == 4 and not parts[3].startswith("h"):
        raise bad
    try:
        return {"mode": parts[0], "n_seeds": int(parts[1]), "steps": int(parts[2]) if len(parts) >= 3 else None,
                "headroom": float(parts[3][1:]) if len(parts) == 4 else None,
                "partial_view": fit == "partial_view", "fit": fit}
    except ValueError:
        raise bad from None


def gradient_config(c: dict) -> GradientConfig:
    """The :class:`GradientConfig` of a parsed configuration (defaults where it says None)."""
    over = {k: c[k] for k in ("steps", "headroom") if c.get(k) is not None}
    return GradientConfig()._replace(**over)


def cv_categories(score: np.ndarray, target: np.ndarray, folds: int = 5, seed: int = 0) -> np.ndarray:
    """``(n,)`` categories of ``score`` under thresholds fitted (``fit_thresholds``, accuracy) on
    the other folds' tools, the same for every configuration. The shipped thresholds were
    fitted to another statistic (``task_function_calibration.py``: the best predicted output
    of each tool's extracted p-tools); a configuration whose winners score higher or lower
    than that statistic is miscategorised by them even where it ranks the tools well."""
    fold = np.random.default_rng(seed).permutation(len(score)) % folds
    out = np.zeros(len(score), int)
    for f in range(folds):
        thr, _ = fit_thresholds(score[fold != f], target[fold != f])
        out[fold == f] = categorize(score[fold == f], thr)
    return out


def assess(path: Path, mass: float, config: str, cache: Path) -> dict:
    """One mesh under one configuration: per task category and raw output, and seconds
    (the shared seeding, fitting and candidates plus every task's own stages); cached."""
    c = parse_config(config)
    grad = gradient_config(c)
    settings = {"file": path.name, "mass": mass, "config": config, "ptool": code_version()}
    if c["mode"] == "gradient":  # random seeding never reads the gradient settings
        settings["gradient"] = list(grad)
    key = hashlib.sha256(json.dumps(settings).encode()).hexdigest()[:16]
    f = cache / config / f"{path.stem}.json"
    if f.is_file():
        d = json.loads(f.read_text())
        if d.get("key") == key:
            return d
    t0 = time.perf_counter()
    res = project_tasks(path, list(TASK_NAMES), mass, n_seeds=c["n_seeds"], mode=c["mode"], gradient=grad,
                        fit_config=FITS[c["fit"]])
    wall = time.perf_counter() - t0
    shared = res[0].seconds["seed_and_fit"] + res[0].seconds["candidates"]
    d = {"key": key, "wall_s": wall, "seconds": shared + sum(task_seconds(r.seconds) for r in res),
         "tasks": {r.task: {"category": r.category, "score": r.score} for r in res}}
    f.parent.mkdir(parents=True, exist_ok=True)
    tmp = f.with_suffix(".tmp")
    tmp.write_text(json.dumps(d))
    os.replace(tmp, f)
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--configs", default="random_20,gradient_10_5,gradient_10_5_hinf,gradient_5_10",
                    help="comma-separated <mode>_<seeds>[_<steps>[_h<headroom>]][_pv|_av]; the first is the reference")
    ap.add_argument("--cache", default="/tmp/ptool_gradient_vs_random")
    ap.add_argument("--draws", type=int, default=2000, help="bootstrap draws")
    ap.add_argument("--limit", type=int, default=None, help="only the first N meshes (smoke test)")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "gradient_vs_random.json"))
    args = ap.parse_args()
    configs = args.configs.split(",")
    for c in configs:
        parse_config(c)
    t_start = time.perf_counter()
    names, tool_ref, data, meshes, masses, use = toolweb_tools(args.limit)
    runs: dict[str, dict[int, dict]] = {c: {} for c in configs}
    # meshes outer, configurations inner: an interrupted run has every configuration on the same tools
    for n, i in enumerate(use):
        for c in configs:
            runs[c][i] = assess(meshes[i], float(masses[i]), c, Path(args.cache))
        if n % 10 == 0 or n == len(use) - 1:
            log(f"  {n + 1}/{len(use)} {meshes[i].stem}: " +
                ", ".join(f"{c} {runs[c][i]['seconds']:.1f} s" for c in configs))
    out = {"n_tools": len(use), "configs": {c: parse_config(c) for c in configs}, "reference": configs[0],
           "gradient_defaults": GradientConfig()._asdict(), "tasks": {}, "mean_over_tasks": {}, "vs_reference": {},
           "seconds_per_tool": {}}
    timed = use[1:] if len(use) > 1 else use  # the first mesh carries the compilations
    for c in configs:
        s = np.array([runs[c][i]["seconds"] for i in timed])
        out["seconds_per_tool"][c] = {"mean": float(s.mean()), "median": float(np.median(s)), "n": len(s)}
    pred: dict[str, dict[str, dict]] = {kind: {c: {} for c in configs} for kind in ("cat", "raw", "cv")}
    truth = {}
    for task in TASK_NAMES:
        target, source = targets(task, names, tool_ref, data)
        ok = [i for i in use if target[i] > 0]
        truth[task] = target[ok]
        rows = {}
        for c in configs:
            pred["raw"][c][task] = np.array([runs[c][i]["tasks"][task]["score"] for i in ok])
            pred["cat"][c][task] = np.array([runs[c][i]["tasks"][task]["category"] for i in ok])
            pred["cv"][c][task] = cv_categories(pred["raw"][c][task], truth[task])
            rows[c] = {m: getattr(metrics, fn)(pred[kind][c][task], truth[task]) for m, (fn, kind) in METRICS.items()}
        out["tasks"][task] = {"target": source, "n_tools": len(ok), "by_config": rows}
    for c in configs:
        out["mean_over_tasks"][c] = {m: float(np.mean([out["tasks"][k]["by_config"][c][m] or 0.0 for k in TASK_NAMES]))
                                     for m in METRICS}
        log(f"{c}: " + ", ".join(f"{m} {v:.3f}" for m, v in out["mean_over_tasks"][c].items()) +
            f", {out['seconds_per_tool'][c]['mean']:.2f} s per tool")
    for c in configs[1:]:
        out["vs_reference"][c] = {
            m: paired_bootstrap(getattr(metrics, fn), pred[kind][configs[0]], pred[kind][c], truth, args.draws)
            for m, (fn, kind) in METRICS.items()}
        log(f"{c} - {configs[0]}: " + ", ".join(f"{m} {d['difference']:+.3f} {np.round(d['ci95'], 3)}"
                                                for m, d in out["vs_reference"][c].items()))
    out["seconds"] = time.perf_counter() - t_start
    emit(out, args.out)


if __name__ == "__main__":
    main()
