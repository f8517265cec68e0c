"""The paper's ablations on a labelled dataset (issue 5), side by side in one run, as JSON.

Configurations: random seeding with 5, 10, 15, 20 seeds (the default vote weights,
``project.DEFAULT_WEIGHTS``); the paper's weights (1, 1) at 20 seeds; the "only fitting"
ablation (task weight 0) at 20 seeds; and the gradient-guided variant at 20, 10 and 5
seeds, so that it can be compared with random seeding at about equal wall time (both
Metric 1 and seconds per tool are reported; run the configurations to be timed against
each other in one call, on an otherwise idle machine). Each configuration is a resumable
``project.evaluate`` run in ``--out/<config>``. Before the first one, every
seed count and mode the configurations use is compiled on the built-in demo cloud
(``--no-warmup`` skips it), so no configuration's seconds include compiling.

    python benchmarks/evaluation_ablations.py ../shared/data/toolartec_dev --out /tmp/ablations
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _baseline import emit  # noqa: E402

from project import TASK_NAMES, evaluate, project_tasks  # noqa: E402
from project.cli import demo_cloud  # noqa: E402

CONFIGS = {
    "random_s5": dict(n_seeds=5), "random_s10": dict(n_seeds=10), "random_s15": dict(n_seeds=15),
    "random_s20": dict(n_seeds=20), "paper_weights_s20": dict(n_seeds=20, weights=(1.0, 1.0)),
    "fit_only_s20": dict(n_seeds=20, weights=(1.0, 0.0)),
    "gradient_s20": dict(n_seeds=20, mode="gradient"), "gradient_s10": dict(n_seeds=10, mode="gradient"),
    "gradient_s5": dict(n_seeds=5, mode="gradient"),
}
KEYS = ("metric1", "accuracy", "balanced_accuracy", "spearman", "selection_hit", "seconds")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("--out", default="/tmp/ptool_ablations")
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--json", default=None, help="also write the JSON here")
    ap.add_argument("--no-warmup", action="store_true", help="do not compile on the demo cloud first")
    args = ap.parse_args()
    names = args.configs.split(",")
    res = {"dataset": args.dataset, "warmup": not args.no_warmup, "configs": {}}
    if not args.no_warmup:  # shapes depend on the seed count (random mode) and the mode (gradient)
        points, mass = demo_cloud()
        seeds = sorted({CONFIGS[n].get("n_seeds", 20) for n in names})
        for n in seeds:
            project_tasks(points, TASK_NAMES, mass, n_seeds=n)
        if any(CONFIGS[n].get("mode") == "gradient" for n in names):
            project_tasks(points, TASK_NAMES, mass, n_seeds=seeds[0], mode="gradient")
    for name in names:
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
