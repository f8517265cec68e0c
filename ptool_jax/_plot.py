"""Pictures of fitted superquadrics over their point clouds (matplotlib, Agg backend).

:func:`plot_fits` writes one PNG with three orthographic views of a cloud (iso, front,
top) and each fitted SQ drawn in its own colour, with a legend: a translucent shaded
surface in the 3D view, a translucent silhouette in the two flat ones. All axes and views
are drawn at one scale (tools are long and thin: an unequal aspect ratio makes a cylinder
look like a box). Figures are built without pyplot and rendered by Agg, so nothing here
needs a display or changes the caller's matplotlib backend.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

__all__ = ["plot_fits", "describe_sq"]

_MAX_DRAWN_POINTS = 5000
_MESH_NU, _MESH_NV = 20, 40  # surface grid of each drawn SQ (profile x around)
# (title, elevation, azimuth) of the three views, in degrees
_VIEWS = (("iso", 25.0, -55.0), ("front (x-z)", 0.0, -90.0), ("top (x-y)", 90.0, -90.0))
_GREY = (0.45, 0.45, 0.45)

_grid_fn = None  # jitted surface_grid, compiled on first use


def _palette(n: int) -> list[tuple[float, float, float]]:
    """``n`` distinct colours (tab10, then tab20 / hsv for more)."""
    from matplotlib import colormaps

    if n <= 10:
        cmap = colormaps["tab10"]
        return [tuple(cmap(i)[:3]) for i in range(n)]
    if n <= 20:
        cmap = colormaps["tab20"]
        return [tuple(cmap(i)[:3]) for i in range(n)]
    cmap = colormaps["hsv"]
    return [tuple(cmap(i / n)[:3]) for i in range(n)]


def _point_palette(n: int) -> list[tuple[float, float, float]]:
    """``n`` colours for segments whose SQs are not matched to them (Dark2, then hsv)."""
    from matplotlib import colormaps

    if n <= 8:
        cmap = colormaps["Dark2"]
        return [tuple(cmap(i)[:3]) for i in range(n)]
    return _palette(n)


def _as_list(sqs) -> list:
    """A Superquadric (single or batched) or a sequence of them -> a list of single SQs."""
    from ._superquadric import Superquadric, unstack

    if sqs is None:
        return []
    if isinstance(sqs, Superquadric):
        return [sqs] if np.ndim(sqs.scale) == 1 else unstack(sqs)
    return list(sqs)


def describe_sq(sq) -> str:
    """Short name of one SQ's form: ``"paraboloid"``, ``"bent"``, ``"tapered"`` or ``"plain"``.

    Inferred from its parameters (the names of :data:`ptool_jax.SUBFITS`), for labels
    when the sub-fit that produced it is not known.
    """
    from ._superquadric import SUPERPARABOLOID

    if int(np.asarray(sq.kind)) == SUPERPARABOLOID:
        return "paraboloid"
    if float(np.asarray(sq.bend)) != 0.0:
        return "bent"
    if np.any(np.asarray(sq.taper) != 0.0):
        return "tapered"
    return "plain"


def _surface_grid(sq) -> np.ndarray:
    """``(nu + 1, nv + 1, 3)`` surface points of one SQ on a closed parameter grid (m)."""
    global _grid_fn
    import jax

    from ._sampling import surface_grid

    if _grid_fn is None:
        _grid_fn = jax.jit(surface_grid, static_argnums=(1, 2))
    pts = np.asarray(_grid_fn(sq, _MESH_NU, _MESH_NV).points).reshape(_MESH_NU + 1, _MESH_NV, 3)
    return np.concatenate([pts, pts[:, :1]], axis=1)  # close the seam around the z axis


def plot_fits(
    points,
    sqs,
    path: str | os.PathLike,
    *,
    segments=None,
    title: str | None = None,
    labels: Sequence[str] | None = None,
    sq_segments: Sequence[int] | None = None,
    seed: int = 0,
) -> str:
    """Draw a cloud and the SQs fitted to it, and save the picture as a PNG.

    Three orthographic views (iso, front = x-z, top = x-y), side by side for a tool
    standing along z or stacked for one lying along x, every view and axis at the same
    scale (mm). The cloud is drawn as small points (at most 5000, a random subset),
    coloured by segment when ``segments`` is given, else grey; each SQ is a translucent
    surface in its own colour, named in a legend under the views.

    Args:
      points: ``(N, 3)`` cloud (m).
      sqs: the fitted SQs: one :class:`~ptool_jax.Superquadric`, a batched one (leading
        axis), or a list of single ones. May be empty.
      path: the PNG to write (its folder must exist).
      segments: optional ``(N,)`` int segment id per point.
      title: figure title (default: none).
      labels: one legend entry per SQ (default: ``"SQ i: <form>"``, the form from
        :func:`describe_sq`), e.g. ``"seg 2: tapered, score 1.2 mm"``.
      sq_segments: optional segment id of each SQ; an SQ then takes the colour of its
        segment's points, so it is clear which part each surface was fitted to.
      seed: seed of the point subsample.
    Returns:
      ``path`` as a string.

    >>> import numpy as np, ptool_jax as pt                      # doctest: +SKIP
    >>> sq = pt.Superquadric.create(scale=[0.02, 0.02, 0.1])     # doctest: +SKIP
    >>> pts = np.asarray(pt.sample_surface(sq, pt.random_key(0), 1000).points)  # doctest: +SKIP
    >>> plot_fits(pts, [sq], "fit.png", labels=["handle"])      # doctest: +SKIP
    'fit.png'
    """
    from matplotlib.figure import Figure  # rendered by Agg; no pyplot, the user's backend is untouched
    from matplotlib.patches import Patch
    from matplotlib.lines import Line2D

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    seg = None if segments is None else np.asarray(segments).reshape(-1)
    if seg is not None and len(seg) != len(pts):
        raise ValueError(f"plot_fits: {len(seg)} segment ids for {len(pts)} points")
    sq_list = _as_list(sqs)
    if labels is not None and len(labels) != len(sq_list):
        raise ValueError(f"plot_fits: {len(labels)} labels for {len(sq_list)} superquadrics")
    if sq_segments is not None and len(sq_segments) != len(sq_list):
        raise ValueError(f"plot_fits: {len(sq_segments)} sq_segments for {len(sq_list)} superquadrics")

    # colours: one per segment id; SQs take their segment's colour, else their own
    seg_ids = [] if seg is None else [int(s) for s in np.unique(seg)]
    if sq_segments is not None and seg is not None:
        ids = sorted(set(seg_ids) | {int(s) for s in sq_segments})
        pal = _palette(len(ids))
        seg_colour = dict(zip(ids, pal))
        sq_colours = [seg_colour[int(s)] for s in sq_segments]
    else:
        pal = _palette(max(len(sq_list), len(seg_ids), 1))
        sq_colours = pal[: len(sq_list)]
        seg_colour = dict(zip(seg_ids, _point_palette(len(seg_ids))))  # hues apart from the SQs' tab10

    # subsample the cloud for drawing
    rng = np.random.default_rng(seed)
    idx = np.arange(len(pts)) if len(pts) <= _MAX_DRAWN_POINTS else rng.choice(len(pts), _MAX_DRAWN_POINTS,
                                                                                replace=False)
    draw = pts[idx]
    if seg is not None:
        pcol = np.array([seg_colour[int(s)] for s in seg[idx]]) if len(idx) else np.zeros((0, 3))
    else:
        pcol = np.array([_GREY])

    grids = [_surface_grid(sq) for sq in sq_list]
    # bounds: the cloud, and the SQs where they stay near it (a bad fit can be huge)
    if len(pts):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
    elif grids:
        allg = np.concatenate([g.reshape(-1, 3) for g in grids])
        lo, hi = allg.min(axis=0), allg.max(axis=0)
    else:
        lo, hi = -np.ones(3), np.ones(3)
    span = float(np.max(hi - lo)) or 1.0
    for g in grids:
        glo, ghi = g.reshape(-1, 3).min(axis=0), g.reshape(-1, 3).max(axis=0)
        lo = np.minimum(lo, np.maximum(glo, lo - 0.5 * span))
        hi = np.maximum(hi, np.minimum(ghi, hi + 0.5 * span))
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) * 1.04 + 1e-3 * span  # a margin; never a zero range

    handles = [Patch(facecolor=c, alpha=0.6, edgecolor=c) for c in sq_colours]
    texts = list(labels) if labels is not None else [f"SQ {i}: {describe_sq(sq)}" for i, sq in enumerate(sq_list)]
    if seg is not None and sq_segments is None and seg_ids:
        handles += [Line2D([], [], ls="", marker="o", ms=5, color=seg_colour[s]) for s in seg_ids]
        texts += [f"points of seg {s}" for s in seg_ids]
    ncol = min(len(handles), 2) if handles else 1  # narrow figures (tall tools) cut wider legends
    legend_in = (0.3 + 0.24 * -(-len(handles) // ncol)) if handles else 0.1

    fig, slots = _layout(2.0 * half, legend_in, bool(title), Figure)
    mm = 1e3  # draw in millimetres: axis labels a researcher can read
    box_lo, box_hi = (centre - half) * mm, (centre + half) * mm
    grids_mm = [np.clip(g, centre - half, centre + half) * mm for g in grids]  # a runaway fit stays in the box
    draw_mm = draw * mm
    for k, (name, elev, azim) in enumerate(_VIEWS):
        if k == 0:
            _draw_iso(_iso_axes(fig, slots[k], 2.0 * half), name, elev, azim, grids_mm, sq_colours, draw_mm, pcol,
                      box_lo, box_hi)
        else:
            axes = (0, 2) if name.startswith("front") else (0, 1)
            _draw_projection(fig.add_subplot(slots[k]), name, axes, grids_mm, sq_colours, draw_mm,
                             pcol, box_lo, box_hi)
    if handles:
        fig.legend(handles, texts, loc="lower center", ncol=ncol, fontsize=9, frameon=False)
    if title:
        fig.suptitle(title, fontsize=12)
    out = os.fspath(path)
    fig.savefig(out, format="png")
    return out


def _iso_extent(size: np.ndarray) -> tuple[float, float]:
    """Width and height of the iso view's drawing of a box of ``size``, over its diagonal."""
    el, az = np.radians(_VIEWS[0][1]), np.radians(_VIEWS[0][2])
    ex = np.array([-np.sin(az), np.cos(az), 0.0])  # screen axes of the iso view
    ey = np.array([-np.cos(az) * np.sin(el), -np.sin(az) * np.sin(el), np.cos(el)])
    n = float(np.linalg.norm(size))
    return float(np.abs(size * ex).sum() / n), float(np.abs(size * ey).sum() / n)


def _iso_axes(fig, slot, size: np.ndarray):
    """A 3D axes whose box drawing fills grid ``slot``.

    matplotlib draws a 3D box inside the largest square of its axes, scaled so its
    diagonal spans about the square (measured: 1.03 x the side at zoom 1); a long flat
    tool would use a sliver of it. So the axes is a square as large as the slot's longer
    side, centred on the slot, transparent, with the zoom set so the box's projection
    fills the slot (with room for the tick labels).
    """
    pos = slot.get_position(fig)
    fw, fh = fig.get_size_inches()
    w_in, h_in = pos.width * fw, pos.height * fh
    side = max(w_in, h_in)
    wf, hf = _iso_extent(size)
    zoom = 0.8 * min(w_in / (1.03 * wf * side), h_in / (1.03 * hf * side))
    cx, cy = pos.x0 + pos.width / 2, pos.y0 + pos.height / 2
    ax = fig.add_axes((cx - side / fw / 2, cy - side / fh / 2, side / fw, side / fh), projection="3d",
                      proj_type="ortho")
    ax.patch.set_visible(False)
    ax._ptool_zoom = float(np.clip(zoom, 0.3, 3.0))
    fig.text(cx, pos.y1, _VIEWS[0][0], ha="center", va="bottom", fontsize=10)
    return ax


def _layout(size: np.ndarray, legend_in: float, has_title: bool, Figure):
    """A figure and three grid slots (iso, front, top), all views at one scale (mm per inch).

    The views go side by side (a tool standing along z) or stacked (a tool lying along
    x), whichever draws them larger on a page of at most 16 x 10 inches. Very thin views
    get a minimum size so their axis labels fit.
    """
    wf, hf = _iso_extent(size)
    n = float(np.linalg.norm(size))
    w = np.array([wf * n, size[0], size[0]])  # drawing width and height of each view (mm or m)
    h = np.array([hf * n, size[2], size[1]])
    floor = 0.1 * max(w.max(), h.max())
    w, h = np.maximum(w, floor), np.maximum(h, floor)
    top_in = 0.55 if has_title else 0.3
    page_w, page_h = 16.0, 10.0
    k = len(w)
    # side by side: per-panel room for y tick labels; below: x labels and the legend
    row_mx, row_my = 0.85 * k + 0.3, legend_in + 0.65 + top_in
    s_row = min((page_w - row_mx) / w.sum(), (page_h - row_my) / h.max())
    col_mx, col_my = 1.3, legend_in + 0.75 * k + top_in
    s_col = min((page_w - col_mx) / w.max(), (page_h - col_my) / h.sum())
    if s_row >= s_col:
        width = max(w.sum() * s_row + row_mx, 7.0)
        height = h.max() * s_row + row_my
        fig = Figure(figsize=(width, height), dpi=100)
        gs = fig.add_gridspec(1, k, width_ratios=w, left=0.75 / width, right=1 - 0.2 / width,
                              bottom=(legend_in + 0.55) / height, top=1 - top_in / height, wspace=0.9 * k / w.sum()
                              / s_row)
        return fig, [gs[0, i] for i in range(k)]
    width = max(w.max() * s_col + col_mx, 7.0)
    height = h.sum() * s_col + col_my
    fig = Figure(figsize=(width, height), dpi=100)
    gs = fig.add_gridspec(k, 1, height_ratios=h, left=0.9 / width, right=1 - 0.35 / width,
                          bottom=(legend_in + 0.5) / height, top=1 - top_in / height,
                          hspace=0.75 * k / h.sum() / s_col)
    return fig, [gs[i, 0] for i in range(k)]


def _draw_iso(ax, name, elev, azim, grids, colours, pts, pcol, lo, hi) -> None:
    """The 3D view: translucent shaded surfaces, the points on top, equal axis scales."""
    ax.computed_zorder = False  # points over the surfaces, always
    for g, colour in zip(grids, colours):
        ax.plot_surface(g[..., 0], g[..., 1], g[..., 2], color=colour, alpha=0.3, linewidth=0,
                        edgecolor="none", antialiased=False, shade=True, rcount=_MESH_NU + 1,
                        ccount=_MESH_NV + 1, zorder=1)
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=1.5, c=pcol, marker=".", linewidths=0, alpha=0.8,
                   depthshade=False, zorder=2)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple((hi - lo) / (hi - lo).max()), zoom=getattr(ax, "_ptool_zoom", 1.0))  # equal scales
    ax.view_init(elev=elev, azim=azim)
    for setter, axis in ((ax.set_xlabel, "x"), (ax.set_ylabel, "y"), (ax.set_zlabel, "z")):
        setter(f"{axis} (mm)", fontsize=8, labelpad=-2)
    ax.tick_params(labelsize=7, pad=0)
    from matplotlib.ticker import MaxNLocator

    frac = (hi - lo) / (hi - lo).max()
    for axis, f in zip((ax.xaxis, ax.yaxis, ax.zaxis), frac):  # fewer ticks on short axes: no overprinting
        axis.set_major_locator(MaxNLocator(nbins=int(np.clip(round(6 * f), 1, 6))))


def _silhouette(g: np.ndarray, i: int, j: int):
    """The projection of a surface grid onto axes ``(i, j)`` as one compound path.

    Every projected grid cell is a sub-path, all wound counter-clockwise: under
    matplotlib's non-zero fill rule the path fills their union, so a translucent patch
    shows the SQ's outline at an even tint however many cells overlap.
    """
    from matplotlib.path import Path

    q = g[..., [i, j]]
    quads = np.stack([q[:-1, :-1], q[1:, :-1], q[1:, 1:], q[:-1, 1:]], axis=2).reshape(-1, 4, 2)
    x, y = quads[..., 0], quads[..., 1]
    area = 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    quads = np.where((area < 0)[:, None, None], quads[:, ::-1], quads)
    quads = quads[np.abs(area) > 0]
    verts = np.concatenate([quads, quads[:, :1]], axis=1).reshape(-1, 2)
    codes = np.tile([Path.MOVETO, Path.LINETO, Path.LINETO, Path.LINETO, Path.CLOSEPOLY], len(quads))
    return Path(verts, codes.astype(Path.code_type))


def _draw_projection(ax, name, axes, grids, colours, pts, pcol, lo, hi) -> None:
    """An orthographic 2D view onto world axes ``axes``: SQ silhouettes under the points."""
    from matplotlib.patches import PathPatch

    i, j = axes
    for g, colour in zip(grids, colours):
        ax.add_patch(PathPatch(_silhouette(g, i, j), facecolor=colour, edgecolor="none", alpha=0.3, zorder=1))
    if len(pts):
        ax.scatter(pts[:, i], pts[:, j], s=1.5, c=pcol, marker=".", linewidths=0, alpha=0.8, zorder=2)
    ax.set_xlim(lo[i], hi[i])
    ax.set_ylim(lo[j], hi[j])
    ax.set_aspect("equal", adjustable="box")
    ax.set_title(name, fontsize=10)
    ax.set_xlabel("xyz"[i] + " (mm)", fontsize=8)
    ax.set_ylabel("xyz"[j] + " (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, lw=0.3, alpha=0.5)
