"""Training sets per task and label source: the authors' Gazebo outputs, or ptool's simulations.

- ``gazebo``: ``toolweb/reference/<task>_training_data_<date>.mat`` (``X`` = the 1564
  reference p-tools, checked equal to ``all_ptools``; ``Y`` = outputs). ``Y`` is the
  median of the *valid* trials in ``output_*.txt`` and **0 where every trial failed**
  (negative codes: -1 failed run; scooping also -4/-5), which would teach the GP that a
  crashed run is a bad tool. Those p-tools are marked ``failed`` and dropped from
  training, never scored 0. (Checked: ``Y`` equals the median of the non-negative trials
  for every p-tool with at least one.) No Gazebo file exists for hammering.
- ``sim``: any labeller ``labeller(vectors (k, 25)) -> (outputs (k,), failed (k,) bool)``;
  :func:`simulation_labeller` wraps ``sims_mjx.simulate``. Labelling is resumable
  (:func:`label_resumable` checkpoints after each chunk).
"""

from __future__ import annotations

import glob
import os
import warnings
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import numpy as np

from ._task_function import data_sha256, ptool_features

__all__ = [
    "GAZEBO_TASKS",
    "GAZEBO_THRESHOLDS",
    "Labeller",
    "TrainingSet",
    "gazebo_set",
    "labelled_set",
    "label_resumable",
    "simulation_labeller",
    "split_holdout",
    "thresholds_for",
]

Labeller = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

#: The original (Gazebo-scale) category thresholds (METHOD.md 7).
GAZEBO_THRESHOLDS: dict[str, tuple[float, float, float]] = {
    "hammering_nail": (0.003, 0.004, 0.0044),
    "lifting_pancake": (0.565, 2.0, 2.6468),
    "rolling_dough": (5.275, 6.822, 8.113),
    "cutting_lasagna": (0.7933, 0.8306, 0.8911),
    "scooping_grains": (1.0, 3.0, 5.0),
}
_RAW_FILES = {
    "cutting_lasagna": "output_3dwh_training_cutting_lasagna.txt",
    "lifting_pancake": "output_3dwh_training_lifting_pancake.txt",
    "rolling_dough": "output_3dwh_training_rolling_dough.txt",
    "scooping_grains": "output_scooping.txt",
}
GAZEBO_TASKS: tuple[str, ...] = tuple(_RAW_FILES)


class TrainingSet(NamedTuple):
    """A labelled set of p-tools for one task.

    vectors: ``(n, 25)`` p-tool vectors.  features: ``(n, 31)`` task-function inputs.
    outputs: ``(n,)`` task outputs (TASKS.md units), NaN where ``failed``.
    failed: ``(n,)`` bool, no valid run (dropped from training).
    task, source: names (``source`` is ``"gazebo"`` or ``"sim"``).
    sha256: hash of (vectors, outputs with failures as NaN) — the model records it.
    notes: human-readable notes on what was checked / dropped.
    """

    vectors: np.ndarray
    features: np.ndarray
    outputs: np.ndarray
    failed: np.ndarray
    task: str
    source: str
    sha256: str
    notes: tuple


def thresholds_for(task: str, source: str) -> tuple[float, float, float]:
    """Category thresholds: the original ones for ``gazebo``; ``sims_mjx``'s calibrated ones for ``sim``."""
    if source == "gazebo":
        if task not in GAZEBO_THRESHOLDS:
            raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(GAZEBO_THRESHOLDS)}")
        return GAZEBO_THRESHOLDS[task]
    if source == "sim":
        from sims_mjx._calibration import thresholds

        return tuple(float(t) for t in thresholds(task))
    raise ValueError(f"label source must be 'gazebo' or 'sim', got {source!r}")


def _parse_trials(path: Path) -> dict[int, list[float]]:
    trials: dict[int, list[float]] = {}
    cur = None
    with open(path) as fh:
        for line in fh:
            s = line.split()
            if not s:
                continue
            if s[0] == "start_trial":
                cur = int(s[1])
                trials[cur] = []
            elif s[0] == "end_trial":
                cur = None
            elif cur is not None:
                trials[cur].append(float(s[0]))
    return trials


def _features(vectors: np.ndarray) -> np.ndarray:
    return np.asarray(ptool_features(np.asarray(vectors, np.float64)))


def gazebo_set(task: str, data_dir: str | os.PathLike | None = None, *, failures: str = "drop") -> TrainingSet:
    """The authors' Gazebo-labelled set for ``task`` (1564 reference p-tools).

    ``failures="drop"`` (default) marks p-tools with no valid trial ``failed``;
    ``"zero"`` keeps the ``.mat``'s 0 for them (the original training set, for comparison).

    Raises ``FileNotFoundError`` without the shared data, ``ValueError`` for hammering
    (no Gazebo outputs were published) or when ``X`` differs from ``all_ptools``.
    """
    import scipy.io

    from ptool_jax import find_data_dir, load_reference_ptools

    if task not in _RAW_FILES:
        raise ValueError(f"no Gazebo outputs for task {task!r}; available: {', '.join(_RAW_FILES)}"
                         + (" (train hammering from simulation labels: labels='sim')" if task == "hammering_nail"
                            else ""))
    d = Path(data_dir) if data_dir is not None else find_data_dir()
    if d is None:
        raise FileNotFoundError("the shared data directory was not found (set PTOOL_DATA)")
    ref = d / "toolweb" / "reference"
    mats = sorted(glob.glob(str(ref / f"{task}_training_data_*.mat")))
    if not mats:
        raise FileNotFoundError(f"{ref}: no {task}_training_data_*.mat")
    m = scipy.io.loadmat(mats[-1])
    X = np.asarray(m["X"], np.float64)
    Y = np.ravel(m["Y"]).astype(np.float64)
    allp, _, _ = load_reference_ptools(ref / "extracted_ptools_22-Nov-2017.mat")
    if X.shape != allp.shape or not np.array_equal(X, allp):
        raise ValueError(f"{mats[-1]}: X differs from all_ptools (max abs diff "
                         f"{np.max(np.abs(X - allp)) if X.shape == allp.shape else 'shape ' + str(X.shape)})")
    notes = [f"X equals all_ptools ({X.shape[0]} p-tools)"]
    failed = ~np.isfinite(Y) | (Y < 0)
    if failed.any():
        notes.append(f"{int(failed.sum())} NaN/negative values in Y")
    raw = ref / _RAW_FILES[task]
    if raw.is_file():
        trials = _parse_trials(raw)
        if sorted(trials) != list(range(1, X.shape[0] + 1)):
            raise ValueError(f"{raw}: expected trials 1..{X.shape[0]}, got {len(trials)} entries")
        no_valid = np.array([not any(v >= 0 for v in trials[i + 1]) for i in range(X.shape[0])])
        med = np.array([np.median([v for v in trials[i + 1] if v >= 0]) if not no_valid[i] else np.nan
                        for i in range(X.shape[0])])
        ok = ~no_valid & ~failed
        mismatch = int(np.sum(~np.isclose(med[ok], Y[ok], rtol=1e-6, atol=1e-6)))
        notes.append(f"{int(no_valid.sum())} p-tools with no valid trial (Y = 0 there in the .mat): dropped")
        notes.append(f"Y = median of valid trials for {int(ok.sum()) - mismatch}/{int(ok.sum())} others")
        if mismatch:
            warnings.warn(f"{task}: {mismatch} Gazebo outputs differ from the median of their valid trials",
                          stacklevel=2)
        failed = failed | no_valid
    else:
        warnings.warn(f"{raw} not found: cannot tell failed Gazebo runs (scored 0) from real zeros", stacklevel=2)
        notes.append("raw trials missing: failures not identified")
    if failures == "zero":
        notes.append("failures='zero': failed p-tools kept with the .mat's output 0 (as the original did)")
        failed = ~np.isfinite(Y) | (Y < 0)
    elif failures != "drop":
        raise ValueError(f"failures must be 'drop' or 'zero', got {failures!r}")
    outputs = np.where(failed, np.nan, Y)
    return TrainingSet(X, _features(X), outputs, failed, task, "gazebo", data_sha256(X, outputs), tuple(notes))


def label_resumable(
    vectors: np.ndarray,
    labeller: Labeller,
    checkpoint: str | os.PathLike | None = None,
    *,
    chunk: int = 64,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Label ``vectors (n, 25)`` in chunks with ``labeller``; resume from ``checkpoint`` (``.npz``).

    The checkpoint holds ``vectors``, ``outputs``, ``failed`` and ``done`` and is rewritten
    after each chunk; one written for other vectors is ignored (with a warning).
    Returns ``(outputs (n,), failed (n,) bool)``; outputs are NaN where failed.
    """
    vectors = np.asarray(vectors, np.float64)
    n = vectors.shape[0]
    outputs = np.full(n, np.nan)
    failed = np.zeros(n, bool)
    done = np.zeros(n, bool)
    path = None if checkpoint is None else Path(checkpoint)
    if path is not None and path.is_file():
        with np.load(path, allow_pickle=False) as z:
            if z["vectors"].shape == vectors.shape and np.array_equal(z["vectors"], vectors):
                outputs, failed, done = z["outputs"].copy(), z["failed"].copy(), z["done"].copy()
            else:
                warnings.warn(f"{path}: checkpoint is for other p-tools; relabelling", stacklevel=2)
    todo = np.flatnonzero(~done)
    for s in range(0, todo.size, chunk):
        idx = todo[s:s + chunk]
        out, fail = labeller(vectors[idx])
        out = np.asarray(out, np.float64).reshape(-1)
        fail = np.asarray(fail, bool).reshape(-1) | ~np.isfinite(out)
        if out.shape != (idx.size,):
            raise ValueError(f"labeller returned {out.shape[0]} outputs for {idx.size} p-tools")
        outputs[idx] = np.where(fail, np.nan, out)
        failed[idx] = fail
        done[idx] = True
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".tmp.npz")
            np.savez(tmp, vectors=vectors, outputs=outputs, failed=failed, done=done)
            os.replace(tmp, path)
        if progress is not None:
            progress(int(done.sum()), n)
    return outputs, failed


def labelled_set(
    task: str,
    vectors: np.ndarray,
    labeller: Labeller,
    *,
    checkpoint: str | os.PathLike | None = None,
    chunk: int = 64,
    progress: Callable[[int, int], None] | None = None,
    source: str = "sim",
) -> TrainingSet:
    """A :class:`TrainingSet` for ``vectors (n, 25)`` labelled by ``labeller`` (resumable)."""
    vectors = np.asarray(vectors, np.float64)
    outputs, failed = label_resumable(vectors, labeller, checkpoint, chunk=chunk, progress=progress)
    notes = (f"{int(failed.sum())} of {vectors.shape[0]} p-tools failed in simulation: dropped",)
    return TrainingSet(vectors, _features(vectors), outputs, failed, task, source, data_sha256(vectors, outputs),
                       notes)


def simulation_labeller(task: str, *, runs: int = 3, seed: int = 0, engine=None) -> Labeller:
    """``sims_mjx.simulate`` as a labeller: median of ``runs`` runs; failed p-tools flagged."""
    def labeller(vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import sims_mjx

        res = sims_mjx.simulate(np.asarray(vectors, np.float64), task, engine=engine, runs=runs, seed=seed)
        return np.asarray(res.output, np.float64), np.asarray(res.failed, bool)

    return labeller


def split_holdout(key: jax.Array, n: int, fraction: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Random ``(train (n - h,), holdout (h,))`` sorted index arrays, ``h = round(fraction n)``."""
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"holdout fraction must be in [0, 1), got {fraction}")
    perm = np.asarray(jax.random.permutation(key, n))
    h = int(round(fraction * n))
    return np.sort(perm[h:]), np.sort(perm[:h])
