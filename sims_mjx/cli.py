"""``ptool simulate``: run a task simulation on p-tools from a file or a segmented mesh.

``ptool simulate --task T (--ptools FILE | --mesh PLY --mass KG) [--engine mjx|mujoco]
[--runs 3] [--seed 0] [--out CSV] [--png OUT]``. ``FILE`` is ``.npy`` or headerless
``.csv``, one 25-number p-tool per row. The output CSV has one row per p-tool, in input
order: ``index,output,run_1,...,run_R,failed,category``. The CLI only parses, calls and
prints; bad input raises ``ValueError`` with a clear message, which ``ptool`` prints as one
``ptool: error: ...`` line with exit code 2, like every other command.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

__all__ = ["add_simulate_parser", "run_simulate", "load_ptools_file", "draw_rollout"]


def add_simulate_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``simulate`` sub-command to ``subparsers`` (its ``func`` is :func:`run_simulate`)."""
    from .tasks import TASK_NAMES

    p = subparsers.add_parser("simulate", help="simulate p-tools on a task (affordance labels)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--task", required=True, choices=TASK_NAMES, help="the task")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--ptools", metavar="FILE", help=".npy or headerless .csv, one 25-number p-tool per row")
    src.add_argument("--mesh", metavar="PLY", help="segmented mesh; its p-tools are extracted first (needs --mass)")
    p.add_argument("--mass", type=float, metavar="KG", help="the tool's mass in kg (with --mesh)")
    p.add_argument("--engine", choices=("mjx", "mujoco"), default=None, help="engine (default: the faster on CPU)")
    p.add_argument("--runs", type=int, default=3, help="jittered runs per p-tool (default 3)")
    p.add_argument("--seed", type=int, default=0, help="perturbation seed (default 0)")
    p.add_argument("--out", metavar="CSV", help="write the per-p-tool results here")
    p.add_argument("--png", metavar="OUT", help="draw a few frames of the first p-tool's nominal rollout")
    p.set_defaults(func=run_simulate)
    return p


def load_ptools_file(path: str) -> np.ndarray:
    """``(K, 25)`` p-tools from ``.npy`` or headerless ``.csv``; ``ValueError`` saying what is wrong otherwise."""
    if not os.path.exists(path):
        raise ValueError(f"no such file: {path}")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".npy", ".csv"):
        raise ValueError(f"--ptools must be .npy or .csv, got {path}")
    try:
        v = np.load(path) if ext == ".npy" else np.loadtxt(path, delimiter=",", ndmin=2)
    except Exception as e:
        raise ValueError(f"cannot read {path}: {e}") from e
    v = np.asarray(v, float)
    if v.ndim == 1 and v.size == 25:
        v = v[None]
    if v.ndim != 2 or v.shape[1] != 25:
        raise ValueError(f"{path} must hold one 25-number p-tool per row, got shape {v.shape}")
    return v


def _summary(res, runs: int) -> str:
    K = len(res.output)
    ok = ~res.failed
    lines = [f"{K} p-tools, {runs} runs each: {int(ok.sum())} scored, {int(res.failed.sum())} failed"]
    run_fail = int(np.sum(~np.isfinite(res.runs)))
    lines.append(f"failed runs: {run_fail} of {res.runs.size}")
    for r in range(runs):
        col = res.runs[:, r]
        f = np.isfinite(col)
        if f.any():
            lines.append(f"run {r + 1}: median {np.median(col[f]):.6g}, min {col[f].min():.6g}, max {col[f].max():.6g}")
        else:
            lines.append(f"run {r + 1}: all failed")
    cats = np.bincount(res.category, minlength=5)
    lines.append("categories: " + ", ".join(f"{c}: {cats[c]}" for c in range(1, 5)) + f", failed: {cats[0]}")
    return "\n".join(lines)


def _write_csv(path: str, res, runs: int) -> None:
    with open(path, "w") as f:
        f.write("index,output," + ",".join(f"run_{r + 1}" for r in range(runs)) + ",failed,category\n")
        for k in range(len(res.output)):
            vals = [f"{x:.9g}" if np.isfinite(x) else "nan" for x in (res.output[k], *res.runs[k])]
            f.write(f"{k}," + ",".join(vals) + f",{int(res.failed[k])},{int(res.category[k])}\n")


def draw_rollout(vector: np.ndarray, task: str, out: str, n_frames: int = 4) -> None:
    """Draw ``n_frames`` frames of the nominal rollout of one p-tool (matplotlib, x-z side view)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco

    from ._geometry import tool_geometry
    from ._simulate import run_steps
    from .tasks import get_task

    mod = get_task(task)
    m = mod.build_spec(tool_geometry(vector, task), np.zeros(6)).compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetData(m, d)
    mujoco.mj_forward(m, d)
    u = mod.controls(m)
    frames = np.linspace(0, run_steps(mod, m), n_frames).astype(int)
    fig, axes = plt.subplots(1, n_frames, figsize=(4 * n_frames, 4))
    step = 0
    for ax, fr in zip(np.atleast_1d(axes), frames):
        while step < fr:
            d.ctrl[:] = u[step]
            mujoco.mj_step(m, d)
            step += 1
        for g in range(m.ngeom):
            if m.geom_rgba[g, 3] == 0:
                continue
            _draw_geom(ax, m, d, g)
        ax.set_aspect("equal")
        ax.autoscale_view()
        ax.set_title(f"{task} t = {d.time:.2f} s")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)


def _draw_geom(ax, m, d, g) -> None:
    import mujoco
    from matplotlib.patches import Polygon

    t, s = int(m.geom_type[g]), m.geom_size[g]
    R, p = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        c = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * s
    elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        a = np.linspace(0, 2 * np.pi, 16)
        c = np.concatenate([np.stack([s[0] * np.cos(a), 0 * a, s[0] * np.sin(a) + h], 1) for h in (-s[1], s[1])])
    elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
        a = np.linspace(0, 2 * np.pi, 16)
        c = np.stack([s[0] * np.cos(a), 0 * a, s[0] * np.sin(a)], 1)
    else:
        return
    w = c @ R.T + p
    xz = w[:, [0, 2]]
    from scipy.spatial import ConvexHull

    try:
        hull = xz[ConvexHull(xz).vertices]
    except Exception:
        return
    ax.add_patch(Polygon(hull, closed=True, fc=tuple(m.geom_rgba[g, :3]), ec="k", lw=0.3, alpha=0.8))


def run_simulate(args: argparse.Namespace) -> int:
    """Run ``ptool simulate`` from parsed ``args``; prints a per-run summary, returns 0."""
    from ._simulate import simulate

    if args.runs < 1:
        raise ValueError("--runs must be at least 1")
    if args.ptools:
        if args.mass is not None:
            raise ValueError("--mass goes with --mesh (a p-tool file holds its masses)")
        v = load_ptools_file(args.ptools)
    else:
        if args.mass is None or not args.mass > 0:
            raise ValueError("--mesh needs --mass KG (positive, the tool's mass)")
        if not os.path.exists(args.mesh):
            raise ValueError(f"no such mesh: {args.mesh}")
        import ptool_jax as pt

        v = np.asarray(pt.extract_ptools(args.mesh, args.mass).vectors)
    res = simulate(v, args.task, engine=args.engine, runs=args.runs, seed=args.seed, progress=True)
    print(_summary(res, args.runs))
    if args.out:
        _write_csv(args.out, res, args.runs)
        print(f"wrote {args.out}", file=sys.stderr)
    if args.png:
        draw_rollout(v[0], args.task, args.png)
        print(f"wrote {args.png}", file=sys.stderr)
    return 0
