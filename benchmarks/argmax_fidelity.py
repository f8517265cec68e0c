"""What limits projection's accuracy: the task function at the vote's winner, or the simulator? (JSON)

Projection picks one candidate p-tool per tool out of thousands (the vote's argmax), and
reports the task function's prediction for it. This benchmark projects every ToolWeb mesh
(the candidates of ``vote_weights.py``, cached under ``--cache``), takes the winner of the
default vote per task, *simulates* that winner (3 runs, resumable under ``--labels``) and
compares, per task over the tools:

- ``spearman_pred_sim``: the task function's prediction against the simulator's output
  for the same p-tool (for sim-trained task functions also ``bias`` = mean(pred - sim) and
  ``rmse``, same units). Low: the task function is what is wrong at the argmax (the
  argmax favours candidates the model overestimates: the winner's curse).
- ``spearman_sim_target``: the simulated winner against the ToolWeb targets (human
  labels for hammering, lifting, scooping; the categories the authors' Gazebo outputs
  imply for rolling and cutting). Low: even a perfect model of the simulator would not
  rank the tools right with these winners (the simulator, or the winner's choice of parts).
- ``spearman_pred_target``: what projection achieves (the product of both).
- ``sim_accuracy``: the winners' simulated categories (the simulator's calibrated
  thresholds) against the targets.

ToolWeb only: the test scans are never used.

    python benchmarks/argmax_fidelity.py --cache /tmp/ptool_votes --labels /tmp/ptool_argmax
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit, log  # noqa: E402
from sims_calibration import targets  # noqa: E402
from vote_weights import task_scores, toolweb_candidates, winner_index  # noqa: E402

from project import DEFAULT_WEIGHTS, TASK_NAMES, resolve_task_function  # noqa: E402
from project import _metrics as metrics  # noqa: E402
from sims_mjx import label_ptools  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", default="/tmp/ptool_votes", help="folder of the per-mesh candidates (vote_weights.py)")
    ap.add_argument("--labels", default="/tmp/ptool_argmax", help="folder of the resumable simulations of the winners")
    ap.add_argument("--tasks", default=",".join(TASK_NAMES))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "argmax_fidelity.json"))
    args = ap.parse_args()
    names, tool_ref, data, use, cands = toolweb_candidates(Path(args.cache), args.seeds)
    out = {"n_tools": len(use), "n_seeds": args.seeds, "weights": list(DEFAULT_WEIGHTS), "tasks": {}}
    for task in args.tasks.split(","):
        t0 = time.perf_counter()
        name, tf = resolve_task_function(task)
        target = targets(task, names, tool_ref, data)[0][use]
        V, pred = np.zeros((len(use), 25)), np.zeros(len(use))
        for k, i in enumerate(use):
            raw, inside = task_scores(name, tf, cands[i])
            j = winner_index(cands[i]["fit"], raw, inside, DEFAULT_WEIGHTS[1] / DEFAULT_WEIGHTS[0])
            V[k], pred[k] = cands[i]["features"][j, :25], raw[j]
        log(f"{task}: simulating {len(V)} winners")
        # keyed by the winners themselves: resumes only the same p-tools (a new fitter or model
        # picks other winners, which go to a fresh folder instead of clashing with old labels)
        key = hashlib.sha256(np.ascontiguousarray(V).tobytes()).hexdigest()[:12]
        sim = label_ptools(V, task, f"{args.labels}/{task}_{key}", chunk=32, progress=False)
        ok = (target > 0) & ~sim.failed
        rec = {"n_tools": int(ok.sum()), "failed_winners": int(sim.failed.sum()),
               "label_source": getattr(tf, "metadata", {}).get("label_source"),
               "spearman_pred_sim": metrics.spearman(pred[ok], sim.output[ok]),
               "spearman_sim_target": metrics.spearman(sim.output[ok], target[ok]),
               "spearman_pred_target": metrics.spearman(pred[target > 0], target[target > 0]),
               "sim_accuracy": metrics.accuracy(sim.category[ok], target[ok]),
               "sim_balanced_accuracy": metrics.balanced_accuracy(sim.category[ok], target[ok]),
               "seconds": time.perf_counter() - t0}
        if rec["label_source"] == "sim":  # same units: how far off the prediction is
            rec["bias"] = float(np.mean(pred[ok] - sim.output[ok]))
            rec["rmse"] = float(np.sqrt(np.mean((pred[ok] - sim.output[ok]) ** 2)))
        out["tasks"][task] = rec
        log(f"  {task}: " + ", ".join(f"{k} {v:.3f}" for k, v in rec.items() if isinstance(v, float)))
    emit(out, args.out)


if __name__ == "__main__":
    main()
