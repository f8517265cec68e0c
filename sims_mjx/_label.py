"""Resumable, chunked labelling of long p-tool lists: nothing computed is lost or computed twice.

``out_dir`` holds ``manifest.json`` (the settings and a hash of the inputs) and one
``chunk_XXXXX.npz`` per finished chunk (written atomically: a temporary file, then a
rename). A restart with the same inputs and settings skips the finished chunks; with
different ones it refuses (``ValueError``) rather than mixing labels.
"""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np

from ._simulate import DEFAULT_ENGINE, SimResult, simulate, validate_ptools

__all__ = ["label_ptools", "DEFAULT_CHUNK"]

DEFAULT_CHUNK = 256
_VERSION = 1


def _manifest(v: np.ndarray, task: str, chunk: int, engine: str, runs: int, seed: int) -> dict:
    from .tasks import get_task

    h = hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()
    man = {"version": _VERSION, "task": task, "n": int(len(v)), "chunk": int(chunk), "engine": engine,
           "runs": int(runs), "seed": int(seed), "inputs_sha256": h}
    # a task module bumps its SCENE_VERSION when its scene or measurement changes, so labels
    # of the old scene are not resumed into the new one (version 1 is left out: the
    # manifests written before versions existed stay valid)
    scene = int(getattr(get_task(task), "SCENE_VERSION", 1))
    if scene != 1:
        man["scene_version"] = scene
    return man


def label_ptools(vectors, task: str, out_dir: str, chunk: int = DEFAULT_CHUNK, engine: str | None = None,
                 runs: int = 3, seed: int = 0, progress: bool = True) -> SimResult:
    """Simulate ``(K, 25)`` p-tools chunk by chunk into ``out_dir``, resuming finished chunks.

    Returns the concatenated :class:`SimResult` in input order (same values as one
    :func:`simulate` call: perturbations do not depend on chunking).
    """
    v = validate_ptools(vectors, task)
    engine = DEFAULT_ENGINE if engine is None else engine
    if int(chunk) < 1:
        raise ValueError(f"chunk must be at least 1, got {chunk}")
    os.makedirs(out_dir, exist_ok=True)
    man = _manifest(v, task, chunk, engine, runs, seed)
    mpath = os.path.join(out_dir, "manifest.json")
    if os.path.exists(mpath):
        with open(mpath) as f:
            old = json.load(f)
        if old != man:
            diff = sorted(k for k in set(old) | set(man) if old.get(k) != man.get(k))
            raise ValueError(f"{out_dir} holds labels of other inputs or settings (differs in {', '.join(diff)}); "
                             "use another out_dir or delete it")
    else:
        with open(mpath, "w") as f:
            json.dump(man, f, indent=1)
    n_chunks = -(-len(v) // int(chunk))
    parts = []
    from ptool_jax._progress import progress_bar

    for c in progress_bar(range(n_chunks), total=n_chunks, enabled=progress, desc=f"label {task}", unit="chunk"):
        path = os.path.join(out_dir, f"chunk_{c:05d}.npz")
        if not os.path.exists(path):
            s, e = c * int(chunk), min(len(v), (c + 1) * int(chunk))
            r = simulate(v[s:e], task, engine=engine, runs=runs, seed=seed)
            tmp = path + ".tmp.npz"
            np.savez(tmp, output=r.output, runs=r.runs, failed=r.failed, reasons=r.reasons.astype(str),
                     category=r.category)
            os.replace(tmp, path)
        with np.load(path) as z:
            parts.append(SimResult(z["output"], z["runs"], z["failed"], z["reasons"].astype(object), z["category"]))
    return SimResult(*(np.concatenate([getattr(p, f) for p in parts]) for f in SimResult._fields))
