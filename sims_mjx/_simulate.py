"""``simulate``: p-tools -> task outputs, the median of jittered runs, failures flagged (never 0).

For each p-tool and run: the tool's primitives (:func:`sims_mjx.tool_geometry`), the
task's scene with the run's pose perturbation, compiled with MuJoCo's C compiler, its
fixed control schedule, one rollout on the chosen engine, the task's measurement on
the recorded trajectory. Run 1 is the nominal pose; the others add a small offset of
the tool pose (uniform, up to :data:`PERTURB_POS_M` per axis and :data:`PERTURB_ROT_RAD`
per angle), drawn from ``(seed, run, the p-tool's bytes)``, so results do not depend on
batching, order or chunking.
"""

from __future__ import annotations

import zlib
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple, Sequence

import mujoco
import numpy as np

from ._calibration import thresholds
from ._engines import ENGINES, MJX_CHUNK, run_models
from ._geometry import tool_geometries
from .tasks import TASK_NAMES, get_task

__all__ = ["SimResult", "simulate", "DEFAULT_ENGINE", "perturbations", "categorize", "validate_ptools",
           "PERTURB_POS_M", "PERTURB_ROT_RAD"]

#: Default engine on a CPU-only machine: MuJoCo C ``rollout``, which on the 2-core CPU
#: ran 31-44x (hammering) to ~1400x (rolling) more tool-rollouts per second than MJX
#: (``benchmarks/sims_speed.py``, ``benchmarks/results/sims_speed.json``; the contact-heavy
#: scenes widen TASKS.md's 8-60x).
DEFAULT_ENGINE = "mujoco"
PERTURB_POS_M = 0.002  # m, per axis
PERTURB_ROT_RAD = float(np.deg2rad(1.0))  # rad, per angle
DEFAULT_BATCH = 256
#: Runs per MuJoCo C call when a task's runs differ in length (its ``run_steps``): the runs
#: are sorted by length and each call lasts its longest run.
LENGTH_GROUP = 64


class SimResult(NamedTuple):
    """Task outputs of ``K`` p-tools (``R`` runs each)."""

    output: np.ndarray  # (K,) median over the non-failed runs; NaN when every run failed
    runs: np.ndarray  # (K, R) each run's output; NaN for a failed run
    failed: np.ndarray  # (K,) bool: every run failed (no usable output)
    reasons: np.ndarray  # (K,) str: '' or 'run i: reason; ...' for the failed runs
    category: np.ndarray  # (K,) int 1-4 from the task's calibrated thresholds, 0 when failed


def validate_ptools(ptools, task: str) -> np.ndarray:
    """``(K, 25)`` float64 copy of ``ptools`` or a ``ValueError`` saying what is wrong."""
    if task not in TASK_NAMES:
        raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(TASK_NAMES)}")
    v = np.array(ptools, dtype=np.float64)
    if v.ndim == 1:
        v = v[None]
    if v.ndim != 2 or v.shape[1] != 25:
        raise ValueError(f"p-tools must have shape (K, 25) (one 25-number p-tool per row), got {v.shape}")
    if v.shape[0] == 0:
        raise ValueError("no p-tools given (K = 0)")
    bad = ~np.all(np.isfinite(v), axis=1)
    if bad.any():
        raise ValueError(f"p-tools must be finite; rows {np.nonzero(bad)[0][:10].tolist()} hold NaN or inf")
    bad = v[:, 24] <= 0
    if bad.any():
        raise ValueError(f"mass (column 24, kg) must be positive; rows {np.nonzero(bad)[0][:10].tolist()}")
    bad = np.any(v[:, [0, 1, 2, 9, 10, 11]] <= 0, axis=1)
    if bad.any():
        raise ValueError(f"SQ scales a1 a2 a3 (columns 0-2, 9-11, m) must be positive; rows "
                         f"{np.nonzero(bad)[0][:10].tolist()}")
    bad = np.any(v[:, [3, 4, 12, 13]] <= 0, axis=1)
    if bad.any():
        raise ValueError(f"shape exponents e1 e2 (columns 3-4, 12-13) must be positive; rows "
                         f"{np.nonzero(bad)[0][:10].tolist()}")
    return v


def perturbations(vector: np.ndarray, runs: int, seed: int) -> np.ndarray:
    """``(runs, 6)`` pose offsets ``(dx, dy, dz m, rx, ry, rz rad)``; row 0 is zeros (nominal)."""
    out = np.zeros((runs, 6))
    h = zlib.crc32(np.ascontiguousarray(vector, dtype=np.float64).tobytes())
    for r in range(1, runs):
        rng = np.random.default_rng([int(seed), r, h])
        out[r, :3] = rng.uniform(-PERTURB_POS_M, PERTURB_POS_M, 3)
        out[r, 3:] = rng.uniform(-PERTURB_ROT_RAD, PERTURB_ROT_RAD, 3)
    return out


def categorize(output: np.ndarray, thresholds: Sequence[float]) -> np.ndarray:
    """``(K,)`` int: 1 + the number of thresholds ``output`` reaches; 0 for NaN (failed)."""
    out = np.asarray(output, float)
    cat = 1 + np.sum(out[:, None] >= np.asarray(thresholds, float)[None], axis=1)
    return np.where(np.isfinite(out), cat, 0).astype(int)


def _compile(mod, tool, pert) -> mujoco.MjModel:
    spec = mod.build_spec(tool, pert)
    for name in ("max_contact_points", "max_geom_pairs"):
        val = getattr(mod, "MJX_" + name.upper(), None)
        if val is not None:
            spec.add_numeric(name=name, data=[float(val)])
    return spec.compile()


def run_steps(mod, model: mujoco.MjModel) -> int:
    """Steps of one run: the task's ``run_steps(model)`` where it has one, else ``N_STEPS``."""
    f = getattr(mod, "run_steps", None)
    n = mod.N_STEPS if f is None else int(f(model))
    if not (0 < n <= mod.N_STEPS and n % mod.RECORD_EVERY == 0):
        raise ValueError(f"{mod.NAME}: run_steps {n} must be a positive multiple of RECORD_EVERY "
                         f"({mod.RECORD_EVERY}) and at most N_STEPS ({mod.N_STEPS})")
    return n


def _rollout(mod, models: list, ctrls: list, steps: list[int], engine: str) -> list[tuple]:
    """Roll out one batch: per run ``(qpos, qvel, sensordata)`` up to its own end, i.e. its
    first ``steps[j] // RECORD_EVERY + 1`` records.

    MuJoCo C runs groups of similar-length runs, each to the group's longest; MJX (one
    compiled length per task) runs all ``N_STEPS`` and the records are cut the same way,
    so both engines measure a run at the same time.
    """
    if engine == "mujoco" and len(set(steps)) > 1:
        order = np.argsort(steps, kind="stable")
        groups = [order[s:s + LENGTH_GROUP] for s in range(0, len(order), LENGTH_GROUP)]
    else:
        groups = [np.arange(len(models))]
    out: list = [None] * len(models)
    for g in groups:
        n = int(max(steps[j] for j in g)) if engine == "mujoco" else mod.N_STEPS
        tr = run_models([models[j] for j in g], np.stack([ctrls[j][:n] for j in g]), n, mod.RECORD_EVERY, engine)
        for i, j in enumerate(g):
            t = steps[j] // mod.RECORD_EVERY + 1
            out[j] = (tr.qpos[i, :t], tr.qvel[i, :t], tr.sensordata[i, :t])
    return out


def simulate(ptools, task: str, engine: str | None = None, runs: int = 3, seed: int = 0,
             batch_size: int = DEFAULT_BATCH, progress: bool = False) -> SimResult:
    """Simulate ``K`` p-tools on a task; ``runs`` jittered runs each, the label is their median.

    Args:
      ptools: ``(K, 25)`` or ``(25,)`` p-tool vectors (m, rad, kg).
      task: one of :data:`sims_mjx.TASK_NAMES`.
      engine: ``"mujoco"`` (C rollout) or ``"mjx"``; default :data:`DEFAULT_ENGINE`.
      runs: runs per p-tool (run 1 nominal, the others perturbed), at least 1.
      seed: perturbation seed; results are deterministic for a seed.
      batch_size: rollouts per engine call (MJX compiles once per task and batch size,
        at most :data:`sims_mjx._engines.MJX_CHUNK`, the size it runs larger batches in;
        a smaller last batch is padded with repeats to keep that size).
      progress: show a progress bar (stderr).
    """
    v = validate_ptools(ptools, task)
    engine = DEFAULT_ENGINE if engine is None else engine
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid engines: {', '.join(ENGINES)}")
    if int(runs) < 1:
        raise ValueError(f"runs must be at least 1, got {runs}")
    if int(batch_size) < 1:
        raise ValueError(f"batch_size must be at least 1, got {batch_size}")
    runs = int(runs)
    mod = get_task(task)
    K = len(v)
    out_runs = np.full((K, runs), np.nan)
    reasons_runs = np.full((K, runs), "", dtype=object)
    from ptool_jax._progress import progress_bar

    tools_per_batch = max(1, int(batch_size) // runs)
    batches = [list(range(s, min(K, s + tools_per_batch))) for s in range(0, K, tools_per_batch)]

    def prepare(ks: list[int]):
        """Geometry, compiled models and controls of one batch's runs (host work)."""
        models, idx, ctrls, steps = [], [], [], []
        for k, tg in zip(ks, tool_geometries(v[ks], task)):
            pert = perturbations(v[k], runs, seed)
            for r in range(runs):
                try:
                    m = _compile(mod, tg, pert[r])
                except Exception as e:  # a tool the compiler rejects is a failed run, not a crash
                    reasons_runs[k, r] = f"compile: {e}".replace("\n", " ")[:200]
                    continue
                models.append(m)
                idx.append((k, r))
                ctrls.append(mod.controls(m))
                steps.append(run_steps(mod, m))
        return models, idx, ctrls, steps

    def score(models, idx, records) -> None:
        for j, (k, r) in enumerate(idx):
            ms = mod.measure(models[j], *records[j])
            if ms.failed or not np.isfinite(ms.output):
                reasons_runs[k, r] = ms.reason or "nan"
            else:
                out_runs[k, r] = ms.output

    # One host thread prepares the next batch and measures the last one while the engine
    # (which releases the GIL) rolls out the current one: the host work no longer leaves
    # the engine's cores idle between batches.
    with ThreadPoolExecutor(1) as host:
        pending = host.submit(prepare, batches[0]) if batches else None
        scored = None
        for i in progress_bar(range(len(batches)), total=K, enabled=progress, desc=task, unit="tool",
                              step=tools_per_batch):
            models, idx, ctrls, steps = pending.result()
            if i + 1 < len(batches):
                pending = host.submit(prepare, batches[i + 1])
            if not models:
                continue
            n_real = len(models)
            shape = min(int(batch_size), MJX_CHUNK)  # MJX's compiled batch (larger ones run in chunks)
            if engine == "mjx" and n_real < shape and K > tools_per_batch:
                pad = shape - n_real  # keep one compiled shape per batch size
                models += [models[-1]] * pad
                ctrls += [ctrls[-1]] * pad
                steps += [steps[-1]] * pad
            records = _rollout(mod, models, ctrls, steps, engine)
            if scored is not None:
                scored.result()  # at most one batch's trajectories wait to be measured
            scored = host.submit(score, models, idx, records)
        if scored is not None:
            scored.result()
    ok = np.isfinite(out_runs)
    failed = ~ok.any(axis=1)
    output = np.full(K, np.nan)
    for k in np.nonzero(~failed)[0]:
        output[k] = float(np.median(out_runs[k, ok[k]]))
    reasons = np.array(["; ".join(f"run {r + 1}: {reasons_runs[k, r]}" for r in range(runs) if reasons_runs[k, r])
                        for k in range(K)], dtype=object)
    return SimResult(output, out_runs, failed, reasons, categorize(output, thresholds(task)))
