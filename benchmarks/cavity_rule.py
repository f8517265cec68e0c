"""Task models compared under projection on ToolWeb (JSON); for scooping, with and without the cavity rule.

Why: a superparaboloid fitted to a bowl and one fitted to the convex end of a solid (a
bottle's shoulder, a rolling pin's end) can have the same parameters, and the scooping
scene renders every superparaboloid action part as an open shell, so a solid's cap
"holds" grains. Projection now leaves out of the scooping vote the candidates whose
action part is such a cap (``ptool_jax.is_cap``, from the cloud's outward normals;
``project.CAVITY_TASKS``). This benchmark projects the 113 ToolWeb meshes once (defaults,
20 seeds, ``--seed`` 0; ``project.score_candidates``, cached under ``--cache``), then replays the
vote per scooping model with the rule off and on: the winner's category under the
model's thresholds against the human labels (accuracy, balanced accuracy, Metric 1,
Spearman of the raw output, the categories called), with paired-bootstrap 95% intervals
over the tools against ``--baseline`` (default the shipped model) without the rule.
``--model NAME=PATH`` adds another model (e.g. one trained by ``sim_task_function.py``); its
thresholds are calibrated the shipped way (each ToolWeb tool's best predicted output over
ptool's own extracted p-tools, ``train.calibrate_thresholds``) unless the file says they were
(``threshold_calibration`` in its metadata, as ``task_function_calibration.py --write`` does).
``--dev DIR ...`` (folders with ``clouds/`` and ``labels_<task>.csv``) reports the
same on those sets: never used for a choice.

``--task`` compares the models of any other task the same way, under projection, against
that task's ToolWeb targets (``sims_calibration.targets``: for rolling and cutting the
categories the authors' Gazebo outputs imply); outside ``project.CAVITY_TASKS`` the rule
leaves nothing out, so each model has one row.

    python benchmarks/cavity_rule.py --model sim=/tmp/scoop_model/scooping_grains.npz \\
        --out benchmarks/results/cavity_rule.json
    python benchmarks/cavity_rule.py --task cutting_lasagna \\
        --model gazebo=train/models/gazebo/cutting_lasagna.npz --out benchmarks/results/task_models_cutting_lasagna.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit, log  # noqa: E402
from sims_calibration import targets  # noqa: E402
from task_function_calibration import our_ptools  # noqa: E402
from vote_weights import candidates, paired_bootstrap, task_scores, toolweb_tools, winner  # noqa: E402

import ptool_jax as pt  # noqa: E402
from project import CAVITY_TASKS, DEFAULT_WEIGHTS, TASK_NAMES  # noqa: E402
from project import _metrics as metrics  # noqa: E402
from train import TaskFunction, calibrate_thresholds  # noqa: E402
from train._task_function import categorise  # noqa: E402

N_SEEDS = 20
MEASURES = ("accuracy", "balanced_accuracy", "metric1")


def winner_output(task: str, tf, c: dict, rule: bool) -> float:
    """The raw output of the vote's winner (the projection's vote, replayed), the rule on or off."""
    raw, inside = task_scores(task, tf, c if rule else {**c, "action_cap": np.zeros_like(c["action_cap"])})
    return winner(c["fit"], raw, inside, DEFAULT_WEIGHTS[1] / DEFAULT_WEIGHTS[0])


def measures(raw: np.ndarray, cat: np.ndarray, truth: np.ndarray) -> dict:
    out = {m: getattr(metrics, m)(cat, truth) for m in MEASURES}
    out["spearman"] = metrics.spearman(raw, truth)
    out["called"] = np.bincount(cat, minlength=5)[1:].tolist()
    return out


def dev_items(folder: Path, task: str) -> list[tuple[str, Path, float, int]]:
    """``(tool, cloud path, mass kg, label)`` of a dev folder's labels of ``task``."""
    files = sorted((folder / "clouds").iterdir())
    out = []
    for r in pt.load_labels(folder / f"labels_{task}.csv"):
        hit = pt.match_label_name(r["name"], [f.name for f in files])
        if hit is None:
            raise SystemExit(f"{folder}: no cloud for labelled tool {r['name']!r}")
        out.append((r["name"], folder / "clouds" / hit, float(r["mass_kg"]), int(r["score"])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="scooping_grains", choices=TASK_NAMES)
    ap.add_argument("--model", action="append", default=[], help="NAME=PATH of another model of the task (.npz)")
    ap.add_argument("--cache", default="/tmp/ptool_cavity_rule", help="folder of the cached candidates")
    ap.add_argument("--ptools", default="/tmp/ours_ptools.npz", help="cache of our extracted ToolWeb p-tools")
    ap.add_argument("--dev", nargs="*", default=[], help="dev folders to report on (never used for a choice)")
    ap.add_argument("--seed", type=int, default=0, help="projection seed")
    ap.add_argument("--baseline", default="shipped", help="the model the others are compared with (rule off)")
    ap.add_argument("--draws", type=int, default=2000, help="bootstrap draws")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args()
    task = args.task
    names, tool_ref, data, meshes, masses, use = toolweb_tools()
    target, source = targets(task, names, tool_ref, data)
    models = {"shipped": (TaskFunction.load(task), {})}
    if args.model:
        Vo, tool_o = our_ptools(args.ptools, names, masses)
        for spec in args.model:
            name, _, path = spec.partition("=")
            tf = TaskFunction.load(path)
            if tf.task != task:
                raise SystemExit(f"--model {spec}: a model of {tf.task}, not of {task}")
            calibrated = "threshold_calibration" in tf.metadata
            if not calibrated:
                thr, _, _ = calibrate_thresholds(tf, Vo, tool_o, target)
                tf.thresholds = np.asarray(thr, np.float64)
            models[name] = (tf, {"path": path, "thresholds_calibrated_here": not calibrated})
    for tf, meta in models.values():
        meta.update({"thresholds": np.asarray(tf.thresholds).tolist(), "label_source": tf.metadata.get("label_source"),
                     "output": tf.metadata.get("output"), "kept": np.asarray(tf.kept).tolist()})
    sets = {"toolweb": [(names[i], meshes[i], float(masses[i]), int(target[i])) for i in use if target[i] > 0]}
    for d in args.dev:
        sets[Path(d).name] = dev_items(Path(d), task)
    if args.baseline not in models:
        raise SystemExit(f"--baseline {args.baseline!r} is none of the models {sorted(models)}")
    res = {"benchmark": "cavity_rule", "task": task, "target": source, "weights": list(DEFAULT_WEIGHTS),
           "cap_below": pt.CAP_BELOW, "seed": args.seed, "models": {k: v[1] for k, v in models.items()},
           "baseline": args.baseline, "sets": {}}
    for set_name, items in sets.items():
        cache = Path(args.cache) / (set_name if args.seed == 0 else f"{set_name}_seed{args.seed}")
        cache.mkdir(parents=True, exist_ok=True)
        log(f"{set_name}: candidates of {len(items)} clouds")
        cands = [candidates(Path(p), m, cache, N_SEEDS, seed=args.seed) for _, p, m, _ in items]
        truth = np.array([t for *_, t in items])
        caps = [int(c["action_cap"].sum()) for c in cands]
        out = {"n_tools": len(items), "tools_with_caps": int(np.sum(np.array(caps) > 0)),
               "caps_per_tool_median": float(np.median(caps)), "configs": {}}
        cats = {}
        for name, (tf, _) in models.items():
            for rule in (False, True) if task in CAVITY_TASKS else (False,):
                raw = np.array([winner_output(task, tf, c, rule) for c in cands])
                cat = categorise(raw, tf.thresholds)
                key = f"{name}{'+rule' if rule else ''}"
                cats[key] = cat
                out["configs"][key] = measures(raw, cat, truth)
                out["configs"][key]["categories"] = {t: int(k) for (t, *_), k in zip(items, cat)}
        if set_name == "toolweb":
            for key in cats:
                if key != args.baseline:
                    out["configs"][key][f"vs_{args.baseline}"] = {
                        m: paired_bootstrap(getattr(metrics, m), {task: cats[args.baseline]}, {task: cats[key]},
                                            {task: truth}, args.draws) for m in MEASURES}
        out["truth"] = {t: int(k) for (t, *_), k in zip(items, truth)}
        res["sets"][set_name] = out
        for key, v in out["configs"].items():
            rho = v["spearman"] if v["spearman"] is None else round(v["spearman"], 3)
            log(f"  {key:16s} " + " ".join(f"{m} {v[m]:.3f}" for m in MEASURES)
                + f" spearman {rho} called {v['called']}")
    emit(res, args.out)


if __name__ == "__main__":
    main()
