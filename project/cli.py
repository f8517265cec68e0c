"""``ptool assess``, ``ptool demo`` and ``ptool evaluate``: argument parsing and printing only."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ptool_jax.cli import _fit_config, _positive_float

from ._defaults import DEFAULT_WEIGHTS, GRADIENT_STEPS

__all__ = ["add_project_parsers", "demo_cloud", "DEMO_TOOL"]

#: The demo's tool: the built-in hammer p-tool of ``sims_mjx.examples``.
DEMO_TOOL = "hammer"
_CATEGORY_NAMES = {1: "no good", 2: "slightly effective", 3: "good with effort", 4: "very good"}


def _weights(text: str) -> tuple[float, float]:
    try:
        w = tuple(float(x) for x in text.split(","))
    except ValueError:
        w = ()
    if len(w) != 2 or min(w) < 0 or sum(w) <= 0:
        raise argparse.ArgumentTypeError(f"expected FIT,TASK weights like 1,1 (non-negative), got {text!r}")
    return w  # type: ignore[return-value]


def _tasks(text: str) -> list[str]:
    from ._task_functions import TASK_NAMES

    names = list(TASK_NAMES) if text == "all" else [t.strip() for t in text.split(",") if t.strip()]
    bad = [t for t in names if t not in TASK_NAMES]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown task {', '.join(bad) or text!r}; valid: all, "
                                         + ", ".join(TASK_NAMES))
    return names


def demo_cloud(seed: int = 0, n: int = 1500) -> tuple[np.ndarray, float]:
    """The demo's cloud: ``(points (2n, 3) m, mass kg)`` rendered from the built-in hammer p-tool."""
    import jax

    import ptool_jax as pt
    from sims_mjx.examples import EXAMPLE_TOOLS

    v = np.asarray(EXAMPLE_TOOLS[DEMO_TOOL], float)
    pts, _ = pt.PTool.from_vector(v).render(jax.random.key(seed), n)
    return np.asarray(pts, float), float(v[24])


def _describe_sq(sq) -> str:
    s = np.asarray(sq.scale) * 1e3
    kind = ("superellipsoid", "superparaboloid")[int(np.asarray(sq.kind))]
    c = np.asarray(sq.centre) * 1e3
    return (f"{kind} {s[0]:.0f} x {s[1]:.0f} x {s[2]:.0f} mm (half-sizes), shape {np.asarray(sq.shape).round(2)}, "
            f"centre ({c[0]:.0f}, {c[1]:.0f}, {c[2]:.0f}) mm")


def _print_result(r, n_points: int) -> None:
    from ._project import task_seconds

    from train import OUTPUTS

    scale = "" if r.score_scale == "raw" else f" ({r.score_scale}: {OUTPUTS.get(r.score_scale, 'its own scale')})"
    print(f"{r.task}: category {r.category} ({_CATEGORY_NAMES[r.category]}), score {r.score:.4g}{scale}, "
          f"fit {r.fit_score * 1e3:.1f} mm, {r.n_in_domain} of {r.n_candidates} candidates in the task function's "
          f"domain, {task_seconds(r.seconds):.1f} s")
    if r.n_in_domain == 0:
        print("  warning: no candidate lies within the task function's training data; the score is an "
              "extrapolation")
    if r.single_part:
        print(f"  one part, grasp and action: {_describe_sq(r.grasp_sq)}; {len(r.grasp_indices)} points")
    else:
        print(f"  grasp  {_describe_sq(r.grasp_sq)}; {len(r.grasp_indices)} of {n_points} points")
        print(f"  action {_describe_sq(r.action_sq)}; {len(r.action_indices)} points")
    T = np.asarray(r.pose)
    print("  pose (cloud -> task frame): rotation rows " + "; ".join(" ".join(f"{x:+.3f}" for x in row)
                                                               for row in T[:3, :3])
          + f"; translation {np.round(T[:3, 3] * 1e3, 1).tolist()} mm")
    com = np.asarray(r.com) * 1e3
    print(f"  mass {r.mass:.3f} kg, centre of mass ({com[0]:.0f}, {com[1]:.0f}, {com[2]:.0f}) mm, "
          f"inertia diag {np.round(np.diag(r.inertia) * 1e4, 3).tolist()} x 1e-4 kg m^2")


def _png_path(base: str, task: str, many: bool) -> str:
    if not many:
        return base
    root, ext = os.path.splitext(base)
    return f"{root}_{task}{ext or '.png'}"


_PARTIAL_HELP = ("fit the seeded clouds with ptool_jax.PARTIAL_VIEW, for single-view scans (on the Kinect dev "
                 "scans more balanced than the defaults; on full views and ToolWeb's meshes less accurate, and "
                 "1.6x slower: docs/RESULTS.md)")


def _run_tasks(cloud, n_points: int, tasks, mass, args, label: str):
    """Project ``cloud`` (points, or a PointCloud whose normals projection uses) of ``n_points``."""
    from . import project_tasks

    t0 = time.perf_counter()
    res = project_tasks(cloud, tasks, mass, n_seeds=args.seeds, mode=args.mode, seed=args.seed,
                        weights=args.weights, fit_config=_fit_config(args), progress=sys.stderr.isatty(),
                        **_gradient_kw(args))
    for r in res:
        _print_result(r, n_points)
    print(f"{label}: {len(tasks)} task(s) in {time.perf_counter() - t0:.1f} s "
          f"(seeding + fitting {res[0].seconds['seed_and_fit']:.1f} s, shared)")
    return res


def _write_outputs(points, res, args, name: str) -> None:
    from ._dataset import result_to_dict
    from ._plot import plot_assessment

    if args.json:
        Path(args.json).write_text(json.dumps({"cloud": name, "results": [result_to_dict(r, True) for r in res]},
                                              indent=1))
        print(f"wrote {args.json}")
    if args.png:
        for r in res:
            p = _png_path(args.png, r.task, len(res) > 1)
            plot_assessment(points, r, p, title=f"{name} - {r.task}: category {r.category} (score {r.score:.3g})")
            print(f"wrote {p}")


def _cmd_assess(args) -> int:
    import ptool_jax as pt

    cloud = pt.load_cloud(args.cloud, units=args.units, estimate_normals=False)
    res = _run_tasks(cloud, len(cloud.points), args.task, args.mass, args, Path(args.cloud).name)
    _write_outputs(cloud.points, res, args, Path(args.cloud).name)
    return 0


def _cmd_demo(args) -> int:
    points, mass = demo_cloud(args.seed)
    print(f"demo: a {DEMO_TOOL} rendered from the built-in p-tool ({len(points)} points, {mass} kg), all tasks")
    res = _run_tasks(points, len(points), args.task, mass, args, "demo")
    _write_outputs(points, res, args, f"built-in {DEMO_TOOL}")
    return 0


def _cmd_evaluate(args) -> int:
    from . import evaluate

    kw = {"fit_config": _fit_config(args)} if args.partial_view else {}  # the default keeps old caches valid
    kw.update(_gradient_kw(args))
    s = evaluate(args.dataset, args.labels, args.tasks, args.out, n_seeds=args.seeds, mode=args.mode,
                 weights=args.weights, seed=args.seed, progress=sys.stderr.isatty(), **kw)
    print((Path(args.out) / "report.md").read_text())
    print(f"wrote {args.out}/summary.json, report.md, confusion.png, results/")
    return 0


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text!r}")
    return v


def _steps(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=_positive_int, default=GRADIENT_STEPS, metavar="N",
                   help=f"Adam steps of --mode gradient (default {GRADIENT_STEPS}; 5 steps at --seeds 10 took "
                        "random seeding's time at 20 seeds on ToolWeb)")


def _gradient_kw(args) -> dict:
    """``{"gradient": GradientConfig(steps=...)}`` in gradient mode, else nothing (so random
    mode's cached evaluation results stay valid)."""
    from ._gradient import GradientConfig

    return {"gradient": GradientConfig(steps=args.steps)} if args.mode == "gradient" else {}


def _common(p: argparse.ArgumentParser, default_task: str | None) -> None:
    if default_task is None:
        p.add_argument("--task", type=_tasks, required=True, metavar="T",
                       help="task name, a comma-separated list, or 'all'")
    else:
        p.add_argument("--task", type=_tasks, default=_tasks(default_task), metavar="T",
                       help=f"task name, list or 'all' (default {default_task})")
    p.add_argument("--seeds", type=int, default=20, help="seeds planted on the cloud (default 20; x 10 radii)")
    p.add_argument("--mode", choices=("random", "gradient"), default="random",
                   help="random seeding (the paper; default) or gradient-guided refinement of the best candidates")
    _steps(p)
    p.add_argument("--weights", type=_weights, default=DEFAULT_WEIGHTS, metavar="FIT,TASK",
                   help="vote weights of fit and task scores (default 1,0.25, chosen on ToolWeb; the paper's 1,1; "
                        "1,0 = only fitting)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--partial-view", action="store_true", help=_PARTIAL_HELP)
    p.add_argument("--json", metavar="OUT", help="write the results (with region point indices) to JSON")
    p.add_argument("--png", metavar="OUT", help="draw cloud, regions, SQs and the posed tool (one PNG per task)")


def add_project_parsers(sub, fmt) -> None:
    """Register ``assess``, ``demo`` and ``evaluate`` on the ``ptool`` subparsers."""
    a = sub.add_parser("assess", formatter_class=fmt, help="assess a tool's cloud for a task (the main job)",
                       description="Predict how well a tool (an unsegmented point cloud and its mass) serves a task: "
                                   "the category 1-4, the score, which part to grasp, which part acts, and how to "
                                   "orient the tool.",
                       epilog="examples:\n  ptool assess spoon.ply --task scooping_grains --mass 0.05 --png spoon.png\n"
                              "  ptool assess hammer.ply --task all --mass 0.5 --json hammer.json")
    a.add_argument("cloud", metavar="CLOUD", help="point cloud / mesh file (.ply .obj .off .stl .pcd .xyz)")
    a.add_argument("--mass", type=_positive_float, required=True, metavar="KG", help="the tool's mass in kg")
    a.add_argument("--units", choices=("m", "mm"), default="m", help="units of the file's coordinates")
    _common(a, None)
    a.set_defaults(func=_cmd_assess)

    d = sub.add_parser("demo", formatter_class=fmt, help="assess a built-in example tool for every task",
                       description="Run 'ptool assess' on a cloud rendered from the built-in hammer p-tool, for "
                                   "every task (no data needed).",
                       epilog="example:\n  ptool demo --png demo.png")
    _common(d, "all")
    d.set_defaults(func=_cmd_demo)

    e = sub.add_parser("evaluate", formatter_class=fmt, help="evaluate on a labelled dataset (the paper's tables)",
                       description="Assess every tool of DATASET_DIR (clouds in DATASET_DIR/clouds or DATASET_DIR) "
                                   "for every task with a labels_<task>.csv (tool,mass_kg,score) and report Metric 1, "
                                   "accuracy, balanced accuracy, confusion matrices, rank correlation, tool selection "
                                   "and the random and constant baselines. Resumable: results/<tool>.json are reused.",
                       epilog="example:\n  ptool evaluate ../shared/data/toolartec_dev --out eval_artec")
    e.add_argument("dataset", metavar="DATASET_DIR")
    e.add_argument("--labels", metavar="DIR", help="folder with labels_<task>.csv (default DATASET_DIR)")
    e.add_argument("--tasks", type=_tasks, default=None, metavar="T", help="tasks (default all with labels)")
    e.add_argument("--seeds", type=int, default=20, help="seeds per tool (default 20)")
    e.add_argument("--mode", choices=("random", "gradient"), default="random")
    _steps(e)
    e.add_argument("--weights", type=_weights, default=DEFAULT_WEIGHTS, metavar="FIT,TASK",
                   help="vote weights (default 1,0.25)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--partial-view", action="store_true", help=_PARTIAL_HELP)
    e.add_argument("--out", default="ptool_evaluation", metavar="DIR", help="output folder")
    e.set_defaults(func=_cmd_evaluate)
