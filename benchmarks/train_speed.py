"""Task-function cost: time and memory to train on 5000 points; prediction throughput.

What it measures:
- ``train``: :func:`train.train_task` with ``labels="sim"`` and a synthetic labeller
  (``sin(150 action_a3) + cos(2 a_theta) + sin(10 mass)`` plus noise) on random valid p-tools,
  6667 labelled so that 5000 remain for training after the 25% holdout; no balancing.
  The first GP + dimension elimination fit hyperparameters on the default random
  subset of 1000 points; the final GP is conditioned on all 5000 (a 5000 x 5000
  Cholesky). Wall time per stage, peak resident memory of the process
  (``resource.getrusage``, includes XLA buffers) and peak Python-heap memory
  (``tracemalloc``, numpy arrays only: XLA's own buffers are invisible to it).
- ``predict``: :meth:`TaskFunction.predict` throughput (p-tools/s, best of 3 after a
  compile call) at batches 1e4 and 1e5 of 31-number inputs, in float64 and float32,
  for the 5000-point synthetic model and the shipped hammering (5000 points) and cutting
  (2006 points) models.

Goal (issue 4): training under 15 minutes per task; prediction above 1e5 p-tools/s.

Run (from the repository root)::

    .venv/bin/python benchmarks/train_speed.py              # full (several minutes on 2 cores)
    .venv/bin/python benchmarks/train_speed.py --quick      # smoke test (500 points, batch 1e4)

Prints one JSON object on stdout; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time
import tracemalloc

import numpy as np


def _random_ptools(rng: np.random.Generator, n: int) -> np.ndarray:
    v = np.zeros((n, 25))
    for off in (0, 9):
        v[:, off:off + 3] = rng.uniform(0.01, 0.08, (n, 3))
        v[:, off + 3:off + 5] = rng.uniform(0.2, 1.5, (n, 2))
        v[:, off + 5:off + 7] = rng.uniform(-0.3, 0.3, (n, 2))
    v[:, 18:21] = rng.uniform(-0.1, 0.1, (n, 3))
    v[:, 21:24] = rng.uniform(-3.0, 3.0, (n, 3))
    v[:, 24] = rng.uniform(0.1, 1.0, n)
    return v


def _labeller(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(int(v[0, 0] * 1e6))
    out = np.sin(150.0 * v[:, 11]) + np.cos(2.0 * v[:, 22]) + np.sin(10.0 * v[:, 24]) + 0.05 * rng.normal(size=len(v))
    return out, np.zeros(len(v), bool)


def _throughput(tf, batch: int, precision: str, repeats: int = 3) -> float:
    import jax.numpy as jnp

    F = jnp.asarray(np.random.default_rng(1).normal(size=(batch, 31)))
    F = F.at[:, tf.kept].set(jnp.asarray(tf.x_train[np.arange(batch) % tf.x_train.shape[0]]))
    tf.predict(F, precision=precision).block_until_ready()
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        tf.predict(F, precision=precision).block_until_ready()
        best = min(best, time.perf_counter() - t)
    return batch / best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="500 training points, batch 1e4 only")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()

    import jax

    import train

    n_train = 500 if args.quick else 5000
    n_label = int(round(n_train / 0.75))
    batches = (10_000,) if args.quick else (10_000, 100_000)
    rng = np.random.default_rng(0)
    V = _random_ptools(rng, n_label)
    print(f"training on {n_train} points ...", file=sys.stderr, flush=True)
    tracemalloc.start()
    t0 = time.perf_counter()
    r = train.train_task("hammering_nail", "sim", labeller=_labeller, vectors=V, balance=False,
                         thresholds=(0.0, 1.0, 2.0), label_chunk=n_label, progress=lambda m: print(m, file=sys.stderr))
    wall = time.perf_counter() - t0
    _, py_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss_peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    res = {
        "benchmark": "train_speed",
        "quick": args.quick,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "jax": jax.__version__,
                    "backend": jax.default_backend()},
        "train": {
            "n_train": r.n_train, "n_holdout": r.n_holdout, "hyperparameter_subset": train.FitConfig().max_subset,
            "wall_s": round(wall, 2), "stages_s": {k: round(v, 2) for k, v in r.timings.items()},
            "peak_rss_mb": round(rss_peak_mb, 1), "peak_python_heap_mb": round(py_peak / 2**20, 1),
            "kept": list(r.kept_names), "holdout_rmse": round(r.holdout_rmse, 4),
            "holdout_rmse_constant": round(r.baseline_rmse, 4),
        },
        "predict": {},
        "goal": {"train_s_max": 900, "predict_per_s_min": 1e5},
    }
    models = {f"synthetic_n{r.n_train}": r.task_function}
    for task in ("hammering_nail", "cutting_lasagna"):  # shipped models (5000 and ~2000 points)
        try:
            models[f"shipped_{task}"] = train.TaskFunction.load(task)
        except FileNotFoundError:
            pass
    for name, tf in models.items():
        row = {"n_train_points": int(tf.x_train.shape[0]), "kept_dims": int(len(tf.kept))}
        for b in batches:
            for prec in ("float64", "float32"):
                print(f"predict {name} batch {b} {prec} ...", file=sys.stderr, flush=True)
                row[f"per_s_batch{b}_{prec}"] = round(_throughput(tf, b, prec))
        res["predict"][name] = row
    res["goal"]["train_met"] = wall < 900
    res["goal"]["predict_met_float64"] = {k: all(v[f"per_s_batch{b}_float64"] >= 1e5 for b in batches)
                                          for k, v in res["predict"].items()}
    import json

    text = json.dumps(res, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
