"""The paper's ablations on a labelled dataset (issue 5), side by side in one run, as JSON.

Configurations: random seeding with 5, 10, 15, 20 seeds (the default vote weights, fit 1
and task 0.5); the paper's weights (1, 1) at 20 seeds; the "only fitting" ablation (task
weight 0) at 20 seeds; and the gradient-guided variant at
fewer seeds, so that it can be compared with random seeding at about equal wall time (both
Metric 1 and seconds per tool are reported). Each configuration is a resumable
``project.evaluate`` run in ``--out/<config>``.

    python benchmarks/evaluation_ablations.py ../shared/data/toolartec_dev --out /tmp/ablations
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit  # noqa: E402

from project import evaluate  # noqa: E402

CONFIGS = {
    "random_s5": dict(n_seeds=5), "random_s10": dict(n_seeds=10), "random_s15": dict(n_seeds=15),
    "random_s20": dict(n_seeds=20), "paper_weights_s20": dict(n_seeds=20, weights=(1.0, 1.0)),
    "fit_only_s20": dict(n_seeds=20, weights=(1.0, 0.0)),
    "gradient_s10": dict(n_seeds=10, mode="gradient"), "gradient_s5": dict(n_seeds=5, mode="gradient"),
}
KEYS = ("metric1", "accuracy", "balanced_accuracy", "spearman", "selection_hit", "seconds")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("--out", default="/tmp/ptool_ablations")
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--json", default=None, help="also write the JSON here")
    args = ap.parse_args()
    res = {"dataset": args.dataset, "configs": {}}
    for name in args.configs.split(","):
        s = evaluate(args.dataset, out_dir=Path(args.out) / name, progress=False, plots=False, **CONFIGS[name])
        res["configs"][name] = {
            "settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in CONFIGS[name].items()},
            "overall": {k: s["overall"].get(k) for k in KEYS},
            "tasks": {t: {k: m.get(k) for k in KEYS if k != "seconds"} for t, m in s["tasks"].items()},
        }
        if args.json:  # after every configuration, so an interrupted run keeps what it measured
            Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    emit(res, args.json)


if __name__ == "__main__":
    main()
