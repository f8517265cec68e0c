"""Speed of the task simulations: MJX vs MuJoCo C rollout side by side, and labelling time (JSON on stdout).

Per registered task whose module exists: tool-rollouts/s of MJX at batch 16, 64, 256
(compile time reported apart: the first call at each batch size minus a second, timed
call) and of MuJoCo C ``rollout`` on the same models, with the ratio C/MJX; then the
time to label 1000 ToolWeb reference p-tools (3 runs each) with the default engine, and
the goal of the issue (five tasks, 5000 p-tools each, under 3 hours) extrapolated from it.

    .venv/bin/python benchmarks/sims_speed.py            # full (tens of minutes)
    .venv/bin/python benchmarks/sims_speed.py --quick    # batch 4, 30 p-tools: a smoke check
    .venv/bin/python benchmarks/sims_speed.py --max-steps 100 --mjx-budget 300 --label 500  # about an hour
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import time

import numpy as np

import ptool_jax as pt
import sims_mjx
from sims_mjx._engines import rollout_mjx, rollout_mujoco
from sims_mjx._geometry import tool_geometries
from sims_mjx._simulate import _compile


def _available_tasks() -> list[str]:
    return [t for t in sims_mjx.TASK_NAMES if importlib.util.find_spec(f"sims_mjx.tasks.{t}") is not None]


def _tools(n: int, seed: int = 0) -> np.ndarray:
    """``n`` ToolWeb reference p-tools (or the example tools, repeated, without the data)."""
    try:
        V = np.asarray(pt.load_reference_ptools()[0], float).reshape(-1, 25)
    except Exception:
        V = np.stack(list(sims_mjx.EXAMPLE_TOOLS.values()))
    rng = np.random.default_rng(seed)
    return V[rng.choice(len(V), n, replace=n > len(V))]


def _models(task: str, V: np.ndarray):
    mod = sims_mjx.get_task(task)
    ms = [_compile(mod, tg, np.zeros(6)) for tg in tool_geometries(V, task)]
    return mod, ms, np.stack([mod.controls(m) for m in ms])


def _timed_steps(mod, max_steps: int | None) -> int:
    """Steps to time: the whole schedule, or the first ``max_steps`` rounded up to whole
    records (the same at every batch size: per-call costs such as batching the models
    would otherwise weigh more at larger batches)."""
    if not max_steps:
        return mod.N_STEPS
    return min(mod.N_STEPS, -(-max_steps // mod.RECORD_EVERY) * mod.RECORD_EVERY)


def bench_task(task: str, batches: list[int], max_steps: int | None = None, mjx_budget_s: float = 600.0,
               mjx: bool = True) -> dict:
    """Side-by-side rates; with ``max_steps`` both engines run only the first steps of the
    schedule (:func:`_timed_steps`) and rollouts/s are full-rollout equivalents
    (steps/s / N_STEPS). MJX runs twice per batch size (compile = first minus second
    call); a batch size whose two MJX calls would take longer than ``mjx_budget_s`` at the
    previous batch size's rate is skipped for MJX and the estimate recorded (MuJoCo C
    still runs); with ``mjx=False`` MJX is not run at all."""
    out = {"batches": {}}
    mjx_rate = None  # steps/s of the previous batch size
    for b in batches:
        mod, ms, u = _models(task, _tools(b, seed=b))
        steps = _timed_steps(mod, max_steps)
        u = u[:, :steps]
        full = steps / mod.N_STEPS
        t0 = time.perf_counter()
        rollout_mujoco(ms, u, steps, mod.RECORD_EVERY)
        t_c = time.perf_counter() - t0
        rec = {"mujoco_rollouts_per_s": b * full / t_c, "mujoco_steps_per_s": b * steps / t_c, "steps_timed": steps}
        estimate = None if mjx_rate is None else 2 * b * steps / mjx_rate
        if not mjx:
            rec["mjx_skipped"] = "not run (--no-mjx)"
        elif estimate is not None and estimate > mjx_budget_s:
            rec["mjx_skipped"] = (f"two calls estimated at {estimate:.0f} s from the previous batch size's "
                                  f"{mjx_rate:.1f} steps/s, over the {mjx_budget_s:.0f} s budget")
        else:
            t0 = time.perf_counter()
            rollout_mjx(ms, u, steps, mod.RECORD_EVERY)
            t_first = time.perf_counter() - t0
            t0 = time.perf_counter()
            rollout_mjx(ms, u, steps, mod.RECORD_EVERY)
            t_j = time.perf_counter() - t0
            mjx_rate = b * steps / t_j
            rec.update({"mjx_rollouts_per_s": b * full / t_j, "mjx_steps_per_s": mjx_rate,
                        "mjx_compile_s": max(t_first - t_j, 0.0), "ratio_mujoco_over_mjx": t_j / t_c})
        out["batches"][str(b)] = rec
    out["n_steps"] = mod.N_STEPS
    return out


def bench_label(task: str, n: int) -> dict:
    V = _tools(n, seed=1)
    t0 = time.perf_counter()
    r = sims_mjx.simulate(V, task, runs=3)
    dt = time.perf_counter() - t0
    return {"n_ptools": n, "runs": 3, "engine": sims_mjx.DEFAULT_ENGINE, "seconds": dt,
            "seconds_per_1000": dt * 1000 / n, "failed": int(r.failed.sum())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="batch 4 and 30 p-tools only")
    ap.add_argument("--tasks", nargs="*", help="subset of tasks (default: all whose modules exist)")
    ap.add_argument("--batches", default=None, help="comma-separated MJX batch sizes (default 16,64,256)")
    ap.add_argument("--max-steps", type=int, default=None,
                    help="time only the first N steps of each schedule (rates are full-rollout equivalents)")
    ap.add_argument("--mjx-budget", type=float, default=600.0,
                    help="skip MJX at a batch size whose two calls would take longer (s, estimated; default 600)")
    ap.add_argument("--no-mjx", action="store_true", help="time MuJoCo C only (for scenes where MJX takes hours)")
    ap.add_argument("--label", type=int, default=None, help="p-tools for the labelling time (default 1000; 0 = skip)")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    args = ap.parse_args()
    tasks = args.tasks or _available_tasks()
    batches = [4] if args.quick else [16, 64, 256]
    if args.batches:
        batches = [int(b) for b in args.batches.split(",")]
    n_label = 30 if args.quick else 1000
    if args.label is not None:
        n_label = args.label
    res = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform()}, "quick": args.quick, "tasks": {}}
    res["max_steps"] = args.max_steps
    for t in tasks:
        res["tasks"][t] = {"speed": bench_task(t, batches, args.max_steps, args.mjx_budget, not args.no_mjx)}
        if n_label:
            res["tasks"][t]["label"] = bench_label(t, n_label)
        if args.out:  # after every task, so a long run that stops keeps what it measured
            _write(res, args.out)
    if n_label and len(res["tasks"]) == len(sims_mjx.TASK_NAMES):
        res["goal"] = labelling_goal({t: v["label"]["seconds_per_1000"] for t, v in res["tasks"].items()})
    text = json.dumps(res, indent=1)
    print(text)
    if args.out:
        _write(res, args.out)


def _write(res: dict, path: str) -> None:
    with open(path, "w") as fh:
        fh.write(json.dumps(res, indent=1) + "\n")


#: The issue's goal: all five tasks labelled for 5000 p-tools each (3 runs) in under 3 hours.
GOAL_PTOOLS, GOAL_HOURS = 5000, 3.0


def labelling_goal(seconds_per_1000: dict[str, float]) -> dict:
    """The time to label ``GOAL_PTOOLS`` p-tools for every task, extrapolated linearly
    from the measured seconds per 1000, against ``GOAL_HOURS``."""
    hours = {t: s * GOAL_PTOOLS / 1000 / 3600 for t, s in seconds_per_1000.items()}
    total = sum(hours.values())
    return {"ptools_per_task": GOAL_PTOOLS, "hours_per_task": hours, "hours_total": total,
            "goal_hours": GOAL_HOURS, "met": total < GOAL_HOURS}


if __name__ == "__main__":
    main()
