"""The ``ptool`` command line: ``ptool fit`` and ``ptool extract``.

A thin layer over the library: parse the arguments, call :mod:`ptool_jax`, print a
table and write JSON / PNG files. Bad input (a missing, empty or corrupt file, a bad
argument) is reported as one line ``ptool: error: <message>`` on stderr with exit
code 2, never a traceback. Lengths are metres in JSON and millimetres in tables.

Try it without any data::

    ptool fit --example --png hammer.png
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import numpy as np

__all__ = ["main", "example_tool_cloud", "EXAMPLE_PARTS"]

_MIN_SEGMENT_POINTS = 20  # smaller segments are skipped by --per-segment
_PROGRESS_FROM = 8  # show a progress bar when fitting more clouds than this
_EXAMPLE_POINTS = 1500  # points sampled on each part of the built-in example
_SQ_KIND_NAMES = ("superellipsoid", "superparaboloid")
#: Label files searched for a tool's mass, in this order: the lifting and scooping files
#: agree with the original authors' extracted p-tools; hammering_nail.csv numbers some
#: tools differently (other masses under the same names) and is only used after them.
_MASS_LABEL_ORDER = ("lifting_pancake.csv", "scooping_grains.csv", "hammering_nail.csv")

#: The built-in example tool (``ptool fit --example``): ``name -> Superquadric.create`` arguments.
EXAMPLE_PARTS: dict[str, dict[str, Any]] = {
    "handle": dict(scale=(0.015, 0.015, 0.12), shape=(0.5, 1.0), taper=(0.1, 0.1)),
    "head": dict(scale=(0.02, 0.02, 0.05), shape=(0.2, 1.0), euler_zyz=(0.0, math.pi / 2, 0.0),
                 centre=(0.0, 0.0, 0.13)),
}

_sample_jit = None


class _UsageError(Exception):
    """Bad arguments or input: reported as ``ptool: error: ...``, exit code 2."""


class _Unavailable(Exception):
    """A feature this installation lacks: ``ptool: error: ...``, exit code 1."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises :class:`_UsageError` (one line, exit 2) instead of printing usage."""

    def error(self, message: str):  # noqa: D102
        raise _UsageError(f"{message} (see '{self.prog} --help')")


# ----------------------------------------------------------------------------- the example


def example_tool_cloud(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The built-in synthetic hammer: ``(points (3000, 3) m, segments (3000,) int)``.

    Two superquadrics (:data:`EXAMPLE_PARTS`): a tapered superellipsoid handle of half-size
    15 x 15 x 120 mm along z, and a box-like head of half-size 20 x 20 x 50 mm turned 90
    degrees about y (so its long axis is x) and centred 130 mm up the handle. 1500 points
    are sampled on each surface; segment 0 is the handle, 1 the head.
    """
    global _sample_jit
    import jax

    from ._sampling import sample_surface
    from ._superquadric import Superquadric

    if _sample_jit is None:
        _sample_jit = jax.jit(sample_surface, static_argnums=2)
    keys = jax.random.split(jax.random.key(seed), len(EXAMPLE_PARTS))
    clouds = [np.asarray(_sample_jit(Superquadric.create(**kw), k, _EXAMPLE_POINTS).points, dtype=np.float64)
              for kw, k in zip(EXAMPLE_PARTS.values(), keys)]
    segments = np.repeat(np.arange(len(clouds)), [len(c) for c in clouds])
    return np.concatenate(clouds), segments


# ----------------------------------------------------------------------------- helpers


class _Cloud(NamedTuple):
    """One cloud to fit: where it came from and its points."""

    file: str  # as given on the command line ("example" for --example)
    file_index: int
    segment: int | None
    points: np.ndarray


def _error(msg: str) -> None:
    print(f"ptool: error: {msg}", file=sys.stderr)


def _note(msg: str) -> None:
    print(f"ptool: {msg}", file=sys.stderr)


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of kilograms, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of kilograms, got {text!r}")
    return v


def _fit_config(args: argparse.Namespace):
    """The fitter settings a command's ``--partial-view`` (or ``ptool fit``'s ``--any-view``) flag asks for."""
    from ._fit import ANY_VIEW, PARTIAL_VIEW, FitConfig

    if getattr(args, "any_view", False):
        return ANY_VIEW
    return PARTIAL_VIEW if args.partial_view else FitConfig()


def _check_output(path: str | None, what: str) -> None:
    """Fail before the (slow) work if an output file cannot be written."""
    if path is None:
        return
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise _UsageError(f"{what} {path}: is a directory")
    if not os.path.isdir(folder):
        raise _UsageError(f"{what} {path}: folder {folder} does not exist")


def _write_json(path: str, obj: Any) -> None:
    with open(path, "w") as fh:
        json.dump(obj, fh, indent=2)
        fh.write("\n")
    _note(f"wrote {path}")


def _mm(v: float) -> str:
    """Metres -> a millimetre string: one decimal, or 3 significant digits below 1 mm."""
    x = v * 1e3
    return f"{x:.1f}" if abs(x) >= 1.0 or x == 0.0 else f"{x:.3g}"


def _print_table(header: Sequence[str], rows: Sequence[Sequence[str]], right: Sequence[bool]) -> None:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]

    def fmt(cells):
        return "  ".join(c.rjust(w) if r else c.ljust(w) for c, w, r in zip(cells, widths, right)).rstrip()

    print(fmt(header))
    for row in rows:
        print(fmt(row))


def _show_warning(message, category, filename, lineno, file=None, line=None, _orig=warnings.showwarning):
    """UnitsWarning as one line ``ptool: warning: ...``; other warnings as usual."""
    from ._io import UnitsWarning

    if issubclass(category, UnitsWarning):
        print(f"ptool: warning: {message}", file=sys.stderr)
    else:
        _orig(message, category, filename, lineno, file, line)


# ----------------------------------------------------------------------------- ptool fit


def _load_clouds(paths: Sequence[str], per_segment: bool, units: str) -> tuple[list[_Cloud], list[tuple]]:
    """Load the files: ``(clouds to fit, per file (points, segment ids or None))``."""
    from ._io import CloudError, load_cloud, validate_points

    clouds: list[_Cloud] = []
    files: list[tuple] = []
    for fi, path in enumerate(paths):
        cloud = load_cloud(path, units=units, estimate_normals=False)
        if not per_segment:
            clouds.append(_Cloud(path, fi, None, cloud.points))
            files.append((cloud.points, None))
            continue
        seg = cloud.segments if cloud.segments is not None else np.zeros(len(cloud.points), np.int64)
        files.append((cloud.points, seg))
        ids = np.unique(seg)
        if len(ids) == 1 and cloud.segments is None:
            _note(f"note: {path} has no segment ids; fitting it whole as segment 0")
        for sid in ids:
            pts = cloud.points[seg == sid]
            if len(pts) < _MIN_SEGMENT_POINTS:
                _note(f"note: {path}: segment {int(sid)} skipped ({len(pts)} point{'s' if len(pts) != 1 else ''}, "
                      f"a fit needs {_MIN_SEGMENT_POINTS})")
                continue
            try:
                validate_points(pts, path=f"{path} segment {int(sid)}", min_points=_MIN_SEGMENT_POINTS)
            except CloudError as e:
                _note(f"note: skipped {e}")
                continue
            clouds.append(_Cloud(path, fi, int(sid), pts))
    return clouds, files


def _fit_records(clouds: Sequence[_Cloud], res) -> list[dict]:
    """One JSON-ready dict per fit (the documented keys, lengths in metres)."""
    from ._fit import SUBFITS

    sq = res.sq
    out = []
    for i, c in enumerate(clouds):
        out.append({
            "file": c.file,
            "segment": c.segment,
            "kind": SUBFITS[int(res.subfit[i])],
            "sq_kind": _SQ_KIND_NAMES[int(sq.kind[i])],
            "scale": [float(v) for v in np.asarray(sq.scale[i])],
            "shape": [float(v) for v in np.asarray(sq.shape[i])],
            "euler_zyz": [float(v) for v in np.asarray(sq.euler_zyz[i])],
            "centre": [float(v) for v in np.asarray(sq.centre[i])],
            "taper": [float(v) for v in np.asarray(sq.taper[i])],
            "bend": float(sq.bend[i]),
            "fit_score": float(res.fit_score[i]),
            "n_points": int(res.n_points[i]),
        })
    return out


def _print_fits(clouds: Sequence[_Cloud], recs: Sequence[dict]) -> None:
    header = ("file", "segment", "kind", "scale (mm)", "shape", "fit score (mm)", "points used")
    rows = []
    for c, r in zip(clouds, recs):
        rows.append((
            os.path.basename(c.file),
            "-" if c.segment is None else str(c.segment),
            r["kind"],
            " x ".join(_mm(v) for v in r["scale"]),
            " ".join(f"{v:.2f}" for v in r["shape"]),
            f"{r['fit_score'] * 1e3:.2f}",
            f"{r['n_points']}/{len(c.points)}",
        ))
    _print_table(header, rows, (False, True, False, True, True, True, True))


def _cmd_fit(args: argparse.Namespace) -> int:
    from ._fit import fit_superquadrics

    if args.example and args.clouds:
        raise _UsageError("give CLOUD files or --example, not both")
    if not args.example and not args.clouds:
        raise _UsageError("no CLOUD file given (try 'ptool fit --example' for a built-in demo)")
    if args.example and args.units != "m":
        raise _UsageError("--units does not apply to --example (its cloud is built in metres)")
    _check_output(args.json, "--json")
    _check_output(args.png, "--png")

    if args.example:
        pts, seg = example_tool_cloud(0)
        clouds = [_Cloud("example", 0, int(s), pts[seg == s]) for s in np.unique(seg)]
        files = [(pts, seg)]
    else:
        clouds, files = _load_clouds(args.clouds, args.per_segment, args.units)
        if not clouds:
            raise _UsageError("nothing to fit: every segment was skipped")

    config = _fit_config(args)
    t0 = time.perf_counter()
    res, refitted = fit_superquadrics([c.points for c in clouds], args.seed, config,
                                      progress=len(clouds) > _PROGRESS_FROM, return_refitted=True)
    elapsed = time.perf_counter() - t0
    recs = _fit_records(clouds, res)
    if args.any_view:  # which fits are --partial-view's refits
        for r, f in zip(recs, refitted):
            r["refitted"] = bool(f)
    _print_fits(clouds, recs)
    print(_fit_summary(clouds, recs, elapsed, args.example), flush=True)
    if args.any_view:
        print(f"--any-view: {int(refitted.sum())} of {len(recs)} refitted with --partial-view's settings, "
              f"{config.then.draws} draws and a second pass against outliers "
              f"(fit score above {config.above:g} x its sampling floor)", flush=True)

    if args.json:
        _write_json(args.json, recs)
    if args.png:
        _plot_first(args.png, clouds, recs, files, res, args.example, args.per_segment)
    return 0


def _fit_summary(clouds: Sequence[_Cloud], recs: Sequence[dict], elapsed: float, example: bool) -> str:
    scores = np.array([r["fit_score"] for r in recs])
    if example:
        parts = []
        for name, r in zip(EXAMPLE_PARTS, recs):
            true = max(EXAMPLE_PARTS[name]["scale"])
            parts.append(f"{name} fitted as {r['kind']}, longest half-size {_mm(max(r['scale']))} mm "
                         f"(true {_mm(true)} mm)")
        return f"example hammer: {'; '.join(parts)}. {len(recs)} fits in {elapsed:.1f} s."
    n_files = len({c.file_index for c in clouds})
    segs = sum(c.segment is not None for c in clouds)
    what = f"{segs} segment{'s' if segs != 1 else ''} of " if segs else ""
    worst = int(np.argmax(scores))
    wc = clouds[worst]
    where = os.path.basename(wc.file) + ("" if wc.segment is None else f" segment {wc.segment}")
    return (f"{len(recs)} superquadric{'s' if len(recs) != 1 else ''} fitted to {what}{n_files} "
            f"file{'s' if n_files != 1 else ''} in {elapsed:.1f} s; fit score mean {scores.mean() * 1e3:.2f} mm, "
            f"worst {scores[worst] * 1e3:.2f} mm ({where}).")


def _plot_first(path, clouds, recs, files, res, example: bool, per_segment: bool) -> None:
    """``plot_fits`` for the first file and its fits."""
    import jax

    from ._plot import plot_fits

    pts, seg = files[0]
    idx = [i for i, c in enumerate(clouds) if c.file_index == 0]
    sqs = [jax.tree.map(lambda v, i=i: v[i], res.sq) for i in idx]
    if per_segment or example:
        labels = [f"seg {clouds[i].segment}: {recs[i]['kind']}, score {recs[i]['fit_score'] * 1e3:.1f} mm"
                  for i in idx]
        sq_segments = [clouds[i].segment for i in idx]
    else:
        labels = [f"{recs[i]['kind']}, score {recs[i]['fit_score'] * 1e3:.1f} mm" for i in idx]
        seg, sq_segments = None, None
    title = "ptool fit --example: synthetic hammer" if example else os.path.basename(clouds[idx[0]].file
                                                                                    if idx else "")
    plot_fits(pts, sqs, path, segments=seg, title=title, labels=labels, sq_segments=sq_segments)
    _note(f"wrote {path}")


# ----------------------------------------------------------------------------- ptool extract


def _label_dirs(mesh: str) -> list[Path]:
    from ._io import find_data_dir

    dirs = []
    sibling = Path(mesh).resolve().parent.parent / "labels"  # toolweb/meshes/x.ply -> toolweb/labels
    if sibling.is_dir():
        dirs.append(sibling)
    data = find_data_dir()
    if data is not None and (data / "toolweb" / "labels").is_dir():
        d = (data / "toolweb" / "labels").resolve()
        if d not in dirs:
            dirs.append(d)
    return dirs


def _find_mass(mesh: str) -> tuple[float, str]:
    """The tool's mass from the ToolWeb label CSVs: ``(kg, the CSV it came from)``."""
    from ._io import CloudError, load_labels, match_label_name

    dirs = _label_dirs(mesh)
    name = os.path.basename(mesh)
    for d in dirs:
        csvs = sorted(d.glob("*.csv"), key=lambda p: (_MASS_LABEL_ORDER.index(p.name)
                                                      if p.name in _MASS_LABEL_ORDER else len(_MASS_LABEL_ORDER),
                                                      p.name))
        for csv in csvs:
            try:
                rows = load_labels(csv)
            except CloudError as e:
                _note(f"note: ignoring label file {e}")
                continue
            hit = match_label_name(name, [r["name"] for r in rows])
            if hit is None:
                continue
            mass = next(r["mass_kg"] for r in rows if r["name"] == hit)
            if mass is not None and mass > 0:
                return float(mass), str(csv)
    where = ", ".join(str(d) for d in dirs) if dirs else "no label folder found"
    raise _UsageError(f"{mesh}: no mass known for this tool (label files searched: {where}); "
                      f"give its mass with --mass KG")


def _cmd_extract(args: argparse.Namespace) -> int:
    from ._io import CloudError

    if not os.path.exists(args.mesh):
        raise CloudError(f"{args.mesh}: no such file")
    _check_output(args.json, "--json")
    if args.mass is not None:
        mass, source = args.mass, None
    else:
        mass, source = _find_mass(args.mesh)
    try:
        from ._ptool import extract_ptools
    except ImportError as e:
        raise _Unavailable(f"p-tool extraction is not available in this installation ({e})") from None

    t0 = time.perf_counter()
    try:
        ex = extract_ptools(args.mesh, mass=mass, key=args.seed)
    except CloudError:
        raise
    except ValueError as e:  # e.g. no segment large enough to fit
        raise _UsageError(f"{args.mesh}: {e}") from None
    elapsed = time.perf_counter() - t0
    vec = np.asarray(ex.vectors, dtype=np.float64).reshape(-1, 25)
    gs, acts = np.asarray(ex.grasp_segment).astype(int), np.asarray(ex.action_segment).astype(int)
    orient, score = np.asarray(ex.orientation).astype(int), np.asarray(ex.fit_score, dtype=np.float64)
    seg_ids = [int(s) for s in np.asarray(ex.segment_ids).reshape(-1)]

    src = f" (from {os.path.basename(source)}; --mass overrides)" if source else ""
    print(f"{os.path.basename(args.mesh)}: {len(seg_ids)} segment{'s' if len(seg_ids) != 1 else ''} "
          f"({', '.join(map(str, seg_ids))}), mass {mass:.4g} kg{src}; {len(vec)} p-tools in {elapsed:.1f} s")
    if len(vec):
        pairs = sorted({(int(g), int(a)) for g, a in zip(gs, acts)})
        rows = []
        for g, a in pairs:
            m = (gs == g) & (acts == a)
            rows.append((str(g), str(a), str(int(m.sum())), f"{score[m].min() * 1e3:.2f}"))
        print()
        _print_table(("grasp seg", "action seg", "p-tools", "best fit score (mm)"), rows, (True,) * 4)
        n_show = min(5, len(vec))
        print(f"\nfirst {n_show} of {len(vec)} p-tools (half-sizes and offset in mm):")
        rows = []
        for k in range(n_show):
            v = vec[k]
            rows.append((str(k), str(gs[k]), str(acts[k]), str(orient[k]),
                         " x ".join(_mm(x) for x in v[0:3]), " x ".join(_mm(x) for x in v[9:12]),
                         ", ".join(_mm(x) for x in v[18:21]), f"{v[24]:.4g}", f"{score[k] * 1e3:.2f}"))
        _print_table(("#", "grasp", "action", "orient", "grasp a1 a2 a3", "action a1 a2 a3",
                      "grasp->action", "mass (kg)", "fit (mm)"), rows, (True,) * 9)
    else:
        print("no p-tools (the tool needs at least two segments)")

    if args.json:
        _write_json(args.json, {
            "file": args.mesh,
            "mass_kg": float(mass),
            "segments": seg_ids,
            "ptools": [
                {"vector": [float(x) for x in vec[k]], "grasp_segment": int(gs[k]), "action_segment": int(acts[k]),
                 "orientation": int(orient[k]), "fit_score": float(score[k])}
                for k in range(len(vec))
            ],
        })
    return 0


# ----------------------------------------------------------------------------- the parser


def _fill(text: str) -> str:
    """Wrap a help paragraph to 79 columns (the raw formatter keeps the example lines as written)."""
    import textwrap

    return textwrap.fill(text, 79)


def _build_parser() -> _Parser:
    fmt = argparse.RawDescriptionHelpFormatter
    p = _Parser(
        prog="ptool",
        formatter_class=fmt,
        description=_fill("Superquadric fits and p-tools of tool point clouds (a JAX reimplementation of "
                          "Abelha & Guerin's tool-affordance method). Lengths: metres in files, mm in tables."),
        epilog="examples:\n"
               "  ptool fit --example --png hammer.png        fit a built-in synthetic hammer (no data needed)\n"
               "  ptool fit --per-segment tool.ply --json fits.json\n"
               "  ptool extract hammer_1_3dwh.ply --json ptools.json\n\n"
               "'ptool COMMAND --help' describes each command.",
    )
    from . import __version__

    p.add_argument("--version", action="version", version=f"ptool {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    f = sub.add_parser(
        "fit", formatter_class=fmt, help="fit superquadrics to point clouds",
        description=_fill("Fit one superquadric (SQ) to each cloud, or one to each segment with --per-segment. "
                          "Four forms are tried (plain, tapered, bent superellipsoid and superparaboloid) and the "
                          "one closest to the points is kept. The fit score is D(P,S) + D(S,P), the mean "
                          "nearest-neighbour distance from the points to a surface sample and back (lower is "
                          "better; with the default 1000 points even an exact fit scores a few mm on a tool-sized "
                          "part, from the sample spacing). Prints a table; --json and --png save the fits."),
        epilog="examples:\n"
               "  ptool fit --example                          demo: a synthetic hammer, one SQ per part\n"
               "  ptool fit --example --png hammer.png --json hammer.json\n"
               "  ptool fit --per-segment hammer_1_3dwh.ply --png hammer.png\n"
               "  ptool fit scan_mm.ply --units mm --json fits.json\n"
               "  ptool fit clouds/*.ply --json fits.json      one SQ per file\n\n"
               + _fill("JSON (--json): a list with one object per fit: file, segment (int, or null without "
                       "--per-segment), kind (plain/tapered/bent/paraboloid), sq_kind "
                       "(superellipsoid/superparaboloid), scale [a1,a2,a3] m, shape [e1,e2], euler_zyz [3] rad, "
                       "centre [3] m, taper [Kx,Ky], bend (bending radius m, 0 = none), fit_score m, n_points "
                       "(points used by the fit, at most 1000); with --any-view also refitted (true where "
                       "--partial-view's settings refitted the cloud)."),
    )
    f.add_argument("clouds", nargs="*", metavar="CLOUD",
                   help="point cloud / mesh files (.ply .obj .off .stl .pcd .xyz)")
    f.add_argument("--example", action="store_true",
                   help="fit the built-in synthetic hammer (handle + head, two segments) instead of files")
    f.add_argument("--per-segment", action="store_true",
                   help="fit one SQ per segment (the PLY 'segm' vertex property, or flat vertex colours); "
                        f"segments with fewer than {_MIN_SEGMENT_POINTS} points are skipped")
    f.add_argument("--units", choices=("m", "mm"), default="m", help="units of the files' coordinates (default m)")
    f.add_argument("--json", metavar="OUT", help="write the fits to this JSON file (metres, radians)")
    f.add_argument("--png", metavar="OUT", help="draw the first cloud and its fits into this PNG (three views)")
    f.add_argument("--seed", type=int, default=0, help="random seed of the fit (default 0)")
    view = f.add_mutually_exclusive_group()
    view.add_argument("--partial-view", action="store_true",
                      help="the cloud shows one side of a whole shape (a single depth image): let the fit extend "
                           "beyond the points (ptool_jax.PARTIAL_VIEW)")
    view.add_argument("--any-view", action="store_true",
                      help="full or partial views, clean or not: fit with the defaults, and refit with "
                           "--partial-view's settings the clouds whose fit scores above 1.08 times its sampling "
                           "floor, what an exact fit to a clean full view scores, the better of two runs on other "
                           "subsets of the points, fitting a cloud again without the points far from its refit "
                           "(ptool_jax.ANY_VIEW)")
    f.set_defaults(func=_cmd_fit)

    e = sub.add_parser(
        "extract", formatter_class=fmt, help="p-tools of a segmented training mesh",
        description=_fill("Extract the p-tools of a segmented mesh (e.g. a ToolWeb model): an SQ per segment, "
                          "then one 25-number p-tool vector per (grasp segment, action segment, orientation). "
                          "Prints the count per segment pair and the first rows; --json saves them all. Without "
                          "--mass the mass is looked up by file name in the ToolWeb label files (../labels/*.csv "
                          "next to the mesh folder, or toolweb/labels/ of the data folder, $PTOOL_DATA)."),
        epilog="examples:\n"
               "  ptool extract toolweb/meshes/hammer_1_3dwh.ply\n"
               "  ptool extract my_tool.ply --mass 0.45 --json my_tool_ptools.json\n\n"
               + _fill("JSON (--json): {file, mass_kg, segments: [ids], ptools: [{vector: [25], grasp_segment, "
                       "action_segment, orientation (0-5), fit_score (m)}, ...]}. Vector layout (0-based): 0-8 "
                       "grasp SQ a1 a2 a3 e1 e2 Kx Ky k t, 9-17 action SQ (same), 18-20 grasp centre -> action "
                       "centre (m), 21-23 action SQ ZYZ Euler angles (rad), 24 mass (kg)."),
    )
    e.add_argument("mesh", metavar="MESH", help="segmented mesh (PLY with a per-vertex 'segm' property)")
    e.add_argument("--mass", type=_positive_float, metavar="KG", help="the tool's mass in kg")
    e.add_argument("--json", metavar="OUT", help="write the p-tools to this JSON file")
    e.add_argument("--seed", type=int, default=0, help="random seed of the fits (default 0)")
    e.set_defaults(func=_cmd_extract)

    from project.cli import add_project_parsers

    add_project_parsers(sub, fmt)
    from sims_mjx.cli import add_simulate_parser

    add_simulate_parser(sub)
    from train.cli import add_train_parser

    add_train_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``ptool`` command line; returns the exit code (0 ok, 2 bad input, 1 unavailable).

    >>> main(["fit", "--example", "--png", "hammer.png"])  # doctest: +SKIP
    """
    from ._io import CloudError, UnitsWarning

    from ._cache import enable_compile_cache

    enable_compile_cache()
    parser = _build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except _UsageError as e:
        _error(str(e))
        return 2
    except SystemExit as e:  # --help, --version
        return int(e.code or 0) if not isinstance(e.code, str) else 2
    if args.command is None:
        _error("choose a command (see 'ptool --help'; try 'ptool demo')")
        return 2
    with warnings.catch_warnings():
        warnings.simplefilter("always", UnitsWarning)
        warnings.showwarning = _show_warning
        try:
            return int(args.func(args))
        except (_UsageError, CloudError, ValueError) as e:
            _error(str(e))
            return 2
        except _Unavailable as e:
            _error(str(e))
            return 1
        except OSError as e:
            where = f"{e.filename}: " if getattr(e, "filename", None) else ""
            _error(f"{where}{e.strerror or e}")
            return 2
        except KeyboardInterrupt:
            _error("interrupted")
            return 130


if __name__ == "__main__":
    sys.exit(main())
