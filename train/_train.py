"""The training pipeline of one task function: first GP -> elimination -> (balancing) -> final GP.

``train_task(task, labels="gazebo")`` trains on the authors' Gazebo outputs;
``train_task(task, labels="sim", labeller=...)`` on simulation labels (``labeller``
defaults to :func:`~train._dataset.simulation_labeller`). 25% of the labelled p-tools
(seeded) are held out before anything is fitted, and every reported error is on them.
With ``out_dir`` the job checkpoints as it goes under ``out_dir/checkpoints/<task>_<labels>/``
(labels, fitted hyperparameters per stage) and a rerun resumes from there.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import numpy as np

from ._balance import balanced_candidates
from ._dataset import Labeller, TrainingSet, gazebo_set, label_resumable, labelled_set, simulation_labeller, \
    split_holdout, thresholds_for
from ._elimination import EliminationResult, EliminationRound, eliminate_dimensions, importances
from ._gp import FitConfig, HyperFit, Standardisation, condition, fit_hyperparameters, standardise
from ._task_function import FEATURE_NAMES, TaskFunction, categorise, data_sha256, ptool_features

__all__ = ["OUTPUTS", "TrainResult", "train_task", "holdout_metrics", "build_task_function", "transform_output"]

#: What a task function can be trained on: the simulator's output itself (``"raw"``), or
#: ``log(1 + output)`` (``"log1p"``, outputs below 0 taken as 0) for counts such as scooping's
#: grains, most of them 0 and a few hundreds, on which an exact GP's one noise level and
#: amplitude degenerate. The key is saved as the model's ``metadata["output"]``.
OUTPUTS: dict[str, str] = {"raw": "the task's output", "log1p": "log(1 + the task's output)"}


def transform_output(y, output: str) -> np.ndarray:
    """``y (...,)`` in task units on the scale ``output`` (a key of :data:`OUTPUTS`); NaN stays NaN."""
    if output not in OUTPUTS:
        raise ValueError(f"output must be one of {', '.join(OUTPUTS)}, got {output!r}")
    y = np.asarray(y, np.float64)
    return y if output == "raw" else np.log1p(np.where(np.isnan(y), y, np.maximum(y, 0.0)))


class TrainResult(NamedTuple):
    """What :func:`train_task` returns.

    task_function: the final :class:`TaskFunction` (saved to ``path`` if ``out_dir``).
    holdout_rmse: RMSE on the holdout, raw output units.
    holdout_accuracy: exact-category accuracy on the holdout (0..1).
    baseline_accuracy: accuracy of always predicting the most common training category.
    baseline_rmse: RMSE of always predicting the training mean.
    holdout_true, holdout_pred: ``(h,)`` raw outputs on the holdout.
    kept: ``(k,)`` kept input indices; kept_names: their names; importance: ``(k,)``
      range / lengthscale in the final fit.
    history: elimination rounds (:class:`~train._elimination.EliminationRound`).
    n_train, n_holdout, n_failed, n_balanced: counts (failed = dropped, no valid run).
    timings: seconds per stage (``dataset``, ``first_fit``, ``balance``, ``final_fit``, ``total``).
    path: the saved model file, or None.  notes: tuple of messages.
    Outputs, RMSEs and the model's thresholds are on the scale ``train_task(output=...)`` chose.
    """

    task_function: TaskFunction
    holdout_rmse: float
    holdout_accuracy: float
    baseline_accuracy: float
    baseline_rmse: float
    holdout_true: np.ndarray
    holdout_pred: np.ndarray
    kept: np.ndarray
    kept_names: tuple
    importance: np.ndarray
    history: tuple
    n_train: int
    n_holdout: int
    n_failed: int
    n_balanced: int
    timings: dict
    path: Path | None
    notes: tuple


def _versions() -> dict:
    import optax
    import tinygp

    import ptool_jax

    return {"ptool": ptool_jax.__version__, "jax": jax.__version__, "tinygp": tinygp.__version__,
            "optax": optax.__version__, "numpy": np.__version__}


def build_task_function(
    params: dict, kept: np.ndarray, X: np.ndarray, y: np.ndarray, st: Standardisation, thresholds,
    metadata: dict | None = None,
) -> TaskFunction:
    """Condition the GP with log-parameters ``params`` on raw ``X (n, 31)``, ``y (n,)`` over ``kept``."""
    kept = np.asarray(kept, int)
    Xs = ((X - st.x_mean) / st.x_std)[:, kept]
    ys = (y - st.y_mean) / st.y_std
    pk = {"log_ell": np.asarray(params["log_ell"])[kept], "log_amp": params["log_amp"],
          "log_noise": params["log_noise"], "mean": params["mean"]}
    alpha = condition(pk, Xs, ys)
    return TaskFunction(x_train=X[:, kept], alpha=alpha, kept=kept, x_mean=st.x_mean[kept], x_std=st.x_std[kept],
                        log_ell=pk["log_ell"], log_amp=pk["log_amp"], log_noise=pk["log_noise"], mean=pk["mean"],
                        y_mean=st.y_mean, y_std=st.y_std, thresholds=thresholds, metadata=metadata)


def holdout_metrics(tf: TaskFunction, features: np.ndarray, y: np.ndarray, y_train: np.ndarray) -> dict:
    """RMSE, category accuracy and constant baselines of ``tf`` on ``features (h, 31)``, ``y (h,)``."""
    pred = np.asarray(tf.predict(features)) if len(y) else np.zeros(0)
    cat_true, cat_pred = tf.category(y), tf.category(pred)
    train_cats = tf.category(y_train)
    mode = int(np.bincount(train_cats, minlength=5).argmax())
    per_cat = {int(c): float(np.mean(cat_pred[cat_true == c] == c)) for c in range(1, 5) if np.any(cat_true == c)}
    return {
        "rmse": float(np.sqrt(np.mean((pred - y) ** 2))) if len(y) else float("nan"),
        "accuracy": float(np.mean(cat_pred == cat_true)) if len(y) else float("nan"),
        "balanced_accuracy": float(np.mean(list(per_cat.values()))) if per_cat else float("nan"),
        "per_category_accuracy": per_cat,
        "baseline_accuracy": float(np.mean(cat_true == mode)) if len(y) else float("nan"),
        "baseline_category": mode,
        "baseline_rmse": float(np.sqrt(np.mean((y - np.mean(y_train)) ** 2))) if len(y) else float("nan"),
        "n": int(len(y)),
        "pred": pred,
    }


def _params_json(p: dict) -> dict:
    return {k: np.asarray(v).tolist() for k, v in p.items()}


def _params_from_json(d: dict) -> dict:
    return {k: np.asarray(v, np.float64) for k, v in d.items()}


def _write_json(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=lambda o: np.asarray(o).tolist()))
    os.replace(tmp, path)


def _read_json(path: Path | None, sha: str) -> dict | None:
    if path is None or not path.is_file():
        return None
    d = json.loads(path.read_text())
    return d if d.get("data_sha256") == sha else None


def _round_json(r: EliminationRound) -> dict:
    return {"kept": r.kept.tolist(), "kept_names": [FEATURE_NAMES[i] for i in r.kept],
            "importance": np.round(r.importance, 6).tolist(), "nll": r.nll, "dropped": r.dropped.tolist()}


def _scene_version(task: str) -> int:
    from sims_mjx.tasks import get_task

    return int(getattr(get_task(task), "SCENE_VERSION", 1))


def train_task(
    task: str,
    labels: str = "gazebo",
    *,
    labeller: Labeller | None = None,
    vectors: np.ndarray | None = None,
    out_dir: str | os.PathLike | None = None,
    balance: bool | None = None,
    n_balanced: int = 5000,
    max_pairs: int = 2000,
    samples_per_pair: int = 100,
    holdout: float = 0.25,
    seed: int = 0,
    config: FitConfig | None = None,
    thresholds=None,
    failures: str = "drop",
    elimination_guard: float | None = None,
    label_chunk: int = 64,
    output: str = "raw",
    progress: bool | Callable[[str], None] = True,
) -> TrainResult:
    """Train (or resume training) the task function of ``task``.

    Args:
      task: ``hammering_nail``, ``lifting_pancake``, ``rolling_dough``, ``cutting_lasagna``
        or ``scooping_grains``.
      labels: ``"gazebo"`` (the authors' outputs; no hammering) or ``"sim"``.
      labeller: ``vectors (k, 25) -> (outputs (k,), failed (k,) bool)`` for ``sim`` (and
        for balancing); default :func:`simulation_labeller` (``sims_mjx.simulate``, 3 runs).
      vectors: ``(n, 25)`` p-tools to label with ``sim`` (default: the 1564 reference
        p-tools of the 116 ToolWeb meshes).
      out_dir: write ``<out_dir>/<task>.npz`` and checkpoints (resumable); None: neither.
      balance: run the paper's balancing (default: on for ``sim``, off for ``gazebo``,
        which has no simulator to label new p-tools).
      n_balanced, max_pairs, samples_per_pair: balancing sizes (see :func:`balanced_candidates`).
      holdout: fraction held out (seeded by ``seed``).
      config: hyperparameter fit settings (:class:`FitConfig`).
      thresholds: ``(3,)`` category thresholds (default :func:`thresholds_for`).
      failures: Gazebo only: ``"drop"`` p-tools with no valid trial, or ``"zero"`` (orig).
      elimination_guard: see :func:`eliminate_dimensions` (None: the paper's rule).
      output: what the GP is trained on, a key of :data:`OUTPUTS`: ``"raw"`` (default) or
        ``"log1p"``; ``thresholds`` stay in task units and are transformed with the outputs.
        Saved as the model's ``metadata["output"]`` (:attr:`TaskFunction.output`).
      progress: print stage messages to stderr (True), stay quiet (False), or a callable.
    """
    t_start = time.perf_counter()
    say = progress if callable(progress) else (
        (lambda m: print(f"[train {task}] {m}", file=sys.stderr, flush=True)) if progress else (lambda m: None))
    config = FitConfig() if config is None else config
    if labels not in ("gazebo", "sim"):
        raise ValueError(f"labels must be 'gazebo' or 'sim', got {labels!r}")
    balance = (labels == "sim") if balance is None else bool(balance)
    # in task units, then on the training scale (checks ``output``)
    thresholds = tuple(float(t) for t in transform_output(
        thresholds_for(task, labels) if thresholds is None else thresholds, output))
    # the initial labels are in task units and shared; the fits, and the balanced p-tools they
    # choose, depend on the training scale
    ck = None if out_dir is None else Path(out_dir) / "checkpoints" / f"{task}_{labels}"
    ck_fit = None if ck is None else (ck if output == "raw" else ck / output)
    key = jax.random.key(seed)
    k_split, k_fit, k_bal, k_final = jax.random.split(key, 4)
    timings: dict[str, float] = {}
    notes: list[str] = []

    # ---------------------------------------------------------------- dataset
    t0 = time.perf_counter()
    if labels == "gazebo":
        data: TrainingSet = gazebo_set(task, failures=failures)
    else:
        if vectors is None:
            from ptool_jax import load_reference_ptools

            vectors = load_reference_ptools()[0]
        if labeller is None:
            labeller = simulation_labeller(task, seed=seed)
        say(f"labelling {len(vectors)} p-tools")
        data = labelled_set(task, vectors, labeller, checkpoint=None if ck is None else ck / "labels_initial.npz",
                            chunk=label_chunk, progress=lambda d, n: say(f"labelled {d}/{n}"))
    notes += list(data.notes)
    ok = ~data.failed
    F, y, V = data.features[ok], transform_output(data.outputs[ok], output), data.vectors[ok]
    tr, ho = split_holdout(k_split, F.shape[0], holdout)
    timings["dataset"] = time.perf_counter() - t0
    say(f"{data.source}: {int(ok.sum())} usable p-tools ({int(data.failed.sum())} failed, dropped); "
        f"{len(tr)} train / {len(ho)} holdout")
    if len(tr) < 5:
        raise ValueError(f"{task}: only {len(tr)} usable training p-tools")

    # ---------------------------------------------------------------- first GP + elimination
    t0 = time.perf_counter()
    st = standardise(F[tr], y[tr])
    Xs, ys = (F[tr] - st.x_mean) / st.x_std, (y[tr] - st.y_mean) / st.y_std
    sha = data_sha256(F[tr], y[tr])
    elim_path = None if ck_fit is None else ck_fit / "elimination.json"
    first_path = None if ck_fit is None else ck_fit / "first_fit.json"
    done = _read_json(elim_path, sha)
    if done is not None:
        say("resuming: elimination checkpoint found")
        params1 = _params_from_json(done["params"])
        kept = np.asarray(done["kept"], int)
        history_json = done["history"]
        nll1 = done["nll"]
    else:
        first_ck = _read_json(first_path, sha)
        first = None
        if first_ck is not None:
            say("resuming: first fit checkpoint found")
            first = HyperFit(_params_from_json(first_ck["params"]), first_ck["nll"], first_ck["steps"],
                             np.asarray(first_ck["subset"], int), first_ck["seconds"])
        else:
            say(f"fitting the first GP on {len(tr)} points ({min(len(tr), config.max_subset)} for hyperparameters)")

        written: list[bool] = []

        def on_round(r: EliminationRound, fit: HyperFit) -> None:
            say(f"elimination: {len(r.kept)} dims, nll {r.nll:.4f}, dropping {len(r.dropped)}: "
                f"{[FEATURE_NAMES[i] for i in r.dropped]}")
            if first_path is not None and first is None and not written:
                written.append(True)
                _write_json(first_path, {"data_sha256": sha, "params": _params_json(fit.params), "nll": fit.nll,
                                         "steps": fit.steps, "subset": fit.subset.tolist(), "seconds": fit.seconds})

        res: EliminationResult = eliminate_dimensions(k_fit, Xs, ys, config=config, first=first, on_round=on_round,
                                                     guard=elimination_guard)
        params1, kept, nll1 = res.fit.params, res.kept, res.fit.nll
        history_json = [_round_json(r) for r in res.history]
        if elim_path is not None:
            _write_json(elim_path, {"data_sha256": sha, "params": _params_json(params1), "kept": kept.tolist(),
                                    "history": history_json, "nll": nll1})
    timings["first_fit"] = time.perf_counter() - t0
    say(f"kept {len(kept)} dims: {[FEATURE_NAMES[i] for i in kept]} ({timings['first_fit']:.1f} s)")
    tf1 = build_task_function(params1, kept, F[tr], y[tr], st, thresholds)

    # ---------------------------------------------------------------- balancing + final GP
    n_bal = 0
    bal_meta = None
    params, F_fin, y_fin, st_fin = params1, F[tr], y[tr], st
    timings["balance"] = 0.0
    timings["final_fit"] = 0.0
    if balance:
        t0 = time.perf_counter()
        if labeller is None:
            raise ValueError("balancing needs a labeller to label the new p-tools (labels='sim', or pass labeller=)")
        say(f"balancing: interpolating close pairs, drawing {n_balanced}")
        br = balanced_candidates(k_bal, V[tr], lambda v: np.asarray(tf1.predict_ptools(v)), thresholds,
                                 n=n_balanced, max_pairs=max_pairs, samples_per_pair=samples_per_pair)
        notes += list(br.warnings)
        say(f"balancing: {br.n_pairs} pairs, {br.n_candidates} candidates, {br.n_valid} valid, drew "
            f"{br.counts.tolist()} per predicted category (available {br.available.tolist()})")
        bal_path = None if ck_fit is None else ck_fit / "labels_balanced.npz"
        out_b, fail_b = label_resumable(br.vectors, labeller, bal_path, chunk=label_chunk,
                                        progress=lambda d, n: say(f"labelled balanced {d}/{n}"))
        okb = ~fail_b
        n_bal = int(okb.sum())
        notes.append(f"balanced set: {n_bal} labelled, {int(fail_b.sum())} failed (dropped)")
        F_fin, y_fin = np.asarray(ptool_features(br.vectors[okb])), transform_output(out_b[okb], output)
        bal_meta = {"n_pairs": br.n_pairs, "n_candidates": br.n_candidates, "n_valid": br.n_valid,
                    "drawn_per_predicted_category": br.counts.tolist(), "available": br.available.tolist(),
                    "true_per_category": np.bincount(categorise(y_fin, thresholds), minlength=5)[1:].tolist(),
                    "n_labelled": n_bal, "n_failed": int(fail_b.sum())}
        timings["balance"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        st_fin = standardise(F_fin, y_fin)
        Xb, yb = (F_fin - st_fin.x_mean) / st_fin.x_std, (y_fin - st_fin.y_mean) / st_fin.y_std
        sha_b = data_sha256(F_fin, y_fin)
        fin_path = None if ck_fit is None else ck_fit / "final_fit.json"
        fin = _read_json(fin_path, sha_b)
        if fin is not None:
            say("resuming: final fit checkpoint found")
            params = _params_from_json(fin["params"])
        else:
            mask = np.zeros(F.shape[1])
            mask[kept] = 1.0
            say(f"fitting the final GP on {n_bal} balanced points")
            fit = fit_hyperparameters(k_final, Xb, yb, mask=mask, init=params1, config=config)
            params = fit.params
            if fin_path is not None:
                _write_json(fin_path, {"data_sha256": sha_b, "params": _params_json(params), "nll": fit.nll})
        timings["final_fit"] = time.perf_counter() - t0
        sha = sha_b

    # ---------------------------------------------------------------- final model + holdout
    imp = importances(params, (F_fin - st_fin.x_mean) / st_fin.x_std)[kept]
    meta = {
        "task": task, "label_source": labels, "inputs": list(FEATURE_NAMES), "n_inputs": len(FEATURE_NAMES),
        # the scene the sim labels came from (a task module bumps SCENE_VERSION when it changes)
        "scene_version": _scene_version(task) if labels == "sim" else None,
        "output": output,
        "kept": kept.tolist(), "kept_names": [FEATURE_NAMES[i] for i in kept],
        "importance": np.round(imp, 6).tolist(), "importance_definition": "range / lengthscale (standardised = raw)",
        "importance_history": history_json,
        "hyperparameters": {**_params_json({k: v for k, v in params.items() if k != "log_ell"}),
                            "log_ell_kept": np.asarray(params["log_ell"])[kept].tolist(),
                            "lengthscale_raw_kept": (np.exp(np.asarray(params["log_ell"])[kept])
                                                     * st_fin.x_std[kept]).tolist()},
        "thresholds": list(thresholds), "category_rule": "1 + number of thresholds <= output",
        "training_data_sha256": sha, "n_train": int(F_fin.shape[0]), "holdout_fraction": holdout, "seed": seed,
        "fit_config": config._asdict(), "balancing": bal_meta, "failures": failures if labels == "gazebo" else "drop",
        "notes": notes, "versions": _versions(), "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    tf = build_task_function(params, kept, F_fin, y_fin, st_fin, thresholds, meta)
    m = holdout_metrics(tf, F[ho], y[ho], y[tr])
    tf.metadata["holdout"] = {k: v for k, v in m.items() if k != "pred"}
    if balance:
        m1 = holdout_metrics(tf1, F[ho], y[ho], y[tr])
        tf.metadata["holdout_first_gp"] = {k: v for k, v in m1.items() if k != "pred"}
    timings["total"] = time.perf_counter() - t_start
    tf.metadata["timings_s"] = {k: round(v, 2) for k, v in timings.items()}
    path = None
    if out_dir is not None:
        path = tf.save(Path(out_dir) / f"{task}.npz")
        say(f"saved {path}")
    say(f"holdout RMSE {m['rmse']:.4g} (constant-mean {m['baseline_rmse']:.4g}), category accuracy "
        f"{m['accuracy']:.3f} (constant {m['baseline_accuracy']:.3f}), {timings['total']:.1f} s")
    return TrainResult(tf, m["rmse"], m["accuracy"], m["baseline_accuracy"], m["baseline_rmse"], y[ho], m["pred"],
                       kept, tuple(FEATURE_NAMES[i] for i in kept), imp, tuple(history_json), int(F_fin.shape[0]),
                       int(len(ho)), int(data.failed.sum()), n_bal, timings, path, tuple(notes))
