"""Projection over a whole dataset: one result file per tool, resumable."""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Sequence

import numpy as np

import ptool_jax as pt

from ._project import ProjectionResult, project_tasks
from ._task_functions import resolve_task_function

__all__ = ["result_to_dict", "project_dataset"]


def _sq_dict(sq) -> dict:
    kind = int(np.asarray(sq.kind))
    return {
        "kind": ("superellipsoid", "superparaboloid")[kind],
        "scale": np.asarray(sq.scale).tolist(), "shape": np.asarray(sq.shape).tolist(),
        "euler_zyz": np.asarray(sq.euler_zyz).tolist(), "centre": np.asarray(sq.centre).tolist(),
        "taper": np.asarray(sq.taper).tolist(), "bend": float(np.asarray(sq.bend)),
    }


def result_to_dict(r: ProjectionResult, with_indices: bool = False) -> dict:
    """A JSON-able summary of a :class:`ProjectionResult` (metres, kg, cloud frame)."""
    d = {
        "task": r.task, "category": r.category, "score": r.score, "score_scale": r.score_scale, "vote": r.vote,
        "fit_score": r.fit_score,
        "mode": r.mode, "ptool": np.asarray(r.vector).tolist(), "single_part": r.single_part,
        "grasp": _sq_dict(r.grasp_sq), "action": _sq_dict(r.action_sq),
        "n_grasp_points": int(len(r.grasp_indices)), "n_action_points": int(len(r.action_indices)),
        "pose_cloud_to_task": np.asarray(r.pose).tolist(), "mass_kg": r.mass,
        "centre_of_mass": np.asarray(r.com).tolist(), "inertia": np.asarray(r.inertia).tolist(),
        "n_candidates": r.n_candidates, "seconds": r.seconds,
        "alternatives": [{"ptool": np.asarray(a.vector).tolist(), "score": a.score, "category": a.category,
                          "fit_score": a.fit_score, "vote": a.vote} for a in r.alternatives],
    }
    if with_indices:
        d["grasp_indices"] = np.asarray(r.grasp_indices).tolist()
        d["action_indices"] = np.asarray(r.action_indices).tolist()
    return d


def _settings_hash(settings: dict) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def project_dataset(paths: Sequence[str | os.PathLike], tasks: Sequence, masses: Sequence[float],
                    out_dir: str | os.PathLike, *, progress: bool = True, **project_kwargs) -> dict[str, dict]:
    """Assess every tool of a dataset for every task; one JSON file per tool in ``out_dir``.

    A tool whose result file exists with the same settings (tasks, mass, projection
    arguments) is read back instead of recomputed, so an interrupted run resumes where
    it stopped; a file written with other settings is recomputed. Files are written
    atomically (temporary file, then rename).

    Args:
      paths: cloud files; tasks: task names or task-function objects (an object's results
        are only reused within the same process); masses: kg, one per path; project_kwargs: for :func:`project_tasks`
        (``n_seeds``, ``mode``, ``weights``, ``seed``, ...).
    Returns:
      ``{tool name (file stem): {"tasks": {task: result dict}, "seconds": float, ...}}``.
    """
    from ptool_jax._progress import progress_bar

    if len(paths) != len(masses):
        raise ValueError(f"{len(paths)} paths but {len(masses)} masses")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    kw = {k: v for k, v in project_kwargs.items() if k != "progress"}
    # a result is reused only with the same task functions (a retrained model or new
    # thresholds changes its fingerprint) and the same ptool version
    fingerprints = [getattr(tf, "fingerprint", lambda: None)() for _, tf in map(resolve_task_function, tasks)]
    results: dict[str, dict] = {}
    for path, mass in progress_bar(list(zip(paths, masses)), total=len(paths), enabled=progress,
                                   desc="projecting tools", unit="tool"):
        name = Path(path).stem
        settings = {"tasks": [t if isinstance(t, str) else f"{getattr(t, 'task', 'custom')}:{id(t)}" for t in tasks],
                    "task_functions": fingerprints, "ptool": pt.__version__,
                    "mass": float(mass), "file": Path(path).name,
                    **{k: (v if isinstance(v, (int, float, str, bool, type(None))) else repr(v))
                       for k, v in sorted(kw.items())}}
        h = _settings_hash(settings)
        f = out / f"{name}.json"
        if f.is_file():
            try:
                old = json.loads(f.read_text())
                if old.get("settings_hash") == h:
                    results[name] = old
                    continue
            except (json.JSONDecodeError, OSError):
                pass
        t0 = time.perf_counter()
        res = project_tasks(path, list(tasks), float(mass), **kw)
        rec = {"tool": name, "file": str(path), "settings": settings, "settings_hash": h,
               "seconds": time.perf_counter() - t0, "tasks": {r.task: result_to_dict(r) for r in res}}
        tmp = f.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(rec, indent=1))
        os.replace(tmp, f)
        results[name] = rec
    return results
