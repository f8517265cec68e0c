"""Fitting superquadrics to point clouds: batched, bounded, robust Levenberg-Marquardt.

The pure core is :func:`fit_points` (one padded cloud, jit/vmap friendly); the host
wrapper :func:`fit_superquadrics` validates, downsamples, pads and fits many clouds of
different sizes with one compiled program, one block of clouds per core.

Per cloud (METHOD.md 2):

1. isolated points (nearest neighbour > 3x the median spacing) are set aside as
   outliers; the rest is centred, rotated into its PCA frame and scaled to unit size;
2. coarse stage: a plain superellipsoid and a superparaboloid from each of the three
   axis assignments of the PCA frame (the paraboloid opening towards the wider side),
   on a few points; the best start of each kind by ``D(P,S) + D(S,P)``;
3. fine stage: bounded LM with Cauchy reweighting on the Solina-Bajcsy cost
   ``sqrt(a1 a2 a3) (F^e1 - 1)`` (a Sampson distance for the superparaboloid, whose
   ``F`` vanishes on its surface; ``FitConfig.cost="radial"`` and
   ``FitConfig.paraboloid_distance="profile"`` take Euclidean distances instead, as
   :data:`PARTIAL_VIEW` does); scales are capped by the data's extent in the SQ's
   own frame (the paper's bounding-box bounds); the tapered sub-fit starts from the
   plain fit with each of its axes as the tapering axis, the bent one from a
   least-squares estimate of the data's bending (``FitConfig.multistart``, for partial
   views, adds tapered and bent starts and superparaboloid starts from a quadric fit);
4. the paper's score ``D(P,S) + D(S,P)`` (mean nearest-neighbour distances between the
   cloud and a surface sample of the same size, metres) of each sub-fit; the lowest
   (on the non-outlier points; the simpler sub-fit on near ties) is chosen and its
   score on all points returned as the fit score.

"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ._aot import exported
from ._lm import lm_minimise
from ._nearest import FAR_POINT, nearest
from ._order import masked_quantile, smallest, valid_first, weighted_median
from ._quadric import box_starts, paraboloid_starts
from ._residuals import (_B, _E, _K, _LOGA, _T, _W, ellipsoid_jacobian, ellipsoid_residuals, local_points,
                         PARABOLOID_DISTANCES, paraboloid_jacobian, paraboloid_local, paraboloid_residuals, undeform)
from ._rotation import matrix_to_euler_zyz, rot_z, rotvec_to_matrix
from ._sampling import _sample_points, _sample_points_normals
from ._superquadric import SUPERELLIPSOID, SUPERPARABOLOID, Superquadric

__all__ = [
    "SUBFITS",
    "PARTIAL_VIEW",
    "ANY_VIEW",
    "Fallback",
    "FitConfig",
    "FitResult",
    "fit_points",
    "fit_superquadric",
    "fit_superquadrics",
    "floor_multiple",
    "prepare_clouds",
    "surface_areas",
    "symmetric_distance",
]

#: Names of the four sub-fits, in the order of ``FitResult.sub_scores``.
SUBFITS = ("plain", "tapered", "bent", "paraboloid")
#: Resampling grids (cells along the profile, around z) of the surface samples behind the
#: scores: the final ``D(P,S) + D(S,P)`` of each sub-fit (n_points samples) and the coarse
#: comparison of starts (n_lm_points samples). About one cell per sample is enough for a
#: distance score and costs half (a third) of the default 48 x 96 grid (measured).
SCORE_GRID = (24, 48)
COARSE_SCORE_GRID = (16, 32)
#: A more complex sub-fit is chosen only if its score beats a simpler one's by more than this fraction.
SIMPLER_WITHIN = 0.01
#: With ``select="points"`` (:func:`_select`), the sub-fits whose ``D(P,S)`` is within
#: ``POINTS_WITHIN`` of the lowest fit the points equally well, and one of them replaces the
#: lowest only if it leaves at least ``SURFACE_MARGIN`` less surface away from the points (its
#: ``D(P,S) + D(S,P)`` that much lower). On ``ANY_VIEW``'s refitted clouds of
#: ``benchmarks/fit_accuracy.py`` (2026-12-25), a closed superellipsoid through a noisy bowl's
#: points came within 1.3% of the bowl's ``D(P,S)``, the bowl's ``D(P,S) + D(S,P)`` 0.09-0.32 of
#: its, while between sub-fits that both fit the shape the ratio was 0.96-1.0: 1% and the lowest
#: ``D(P,S) + D(S,P)`` among the near ones (the rule before) lost such bowls, 3% without the
#: margin a noisy tapered shape (docs/RESULTS.md).
POINTS_WITHIN = 0.03
SURFACE_MARGIN = 0.25

_NPAR = 14  # solver parameters (layout: :mod:`._residuals`; normalised PCA frame)


class FitConfig(NamedTuple):
    """Static fitting settings (hashable; changing one recompiles).

    n_points: clouds are downsampled to this many points (paper: 1000).
    n_lm_points: points used inside the LM iterations (a random subset).
    n_coarse_points, n_coarse_stages: the coarse stage that picks the axis assignment
      (least squares, then robust), compared by ``D(P,S) + D(S,P)``.
    n_stages, n_inner: LM stages (of ``n_inner`` iterations) of the fine stage (robust).
      6 iterations per stage (8 until 2026-12) were as accurate on ToolWeb's segments
      (``benchmarks/fit_toolweb.py``: median relative score 0.0605 against 0.0602, 86% below
      0.1 either way) and on ``benchmarks/fit_accuracy.py`` for 3/4 of the LM work; 5 was as
      good on the synthetic clouds but not on ToolWeb (83% below 0.1).
    n_refine_stages: LM stages of the tapered and bent sub-fits, started from the plain
      fit (the three tapered starts are compared by a trimmed mean of squared residuals).
    robust: Cauchy reweighting against outliers.
    cost: the superellipsoid sub-fits' residual: ``"solina"`` (default: the paper's
      Solina-Bajcsy cost) or ``"radial"`` (the radial Euclidean distance).
    paraboloid_distance: the superparaboloid sub-fit's residual: ``"sampson"`` (default:
      ``F / |grad F|``, a first-order distance) or ``"profile"`` (the Euclidean distance to its
      profile in each point's vertical half-plane, :func:`._residuals._profile_terms`; on in
      :data:`PARTIAL_VIEW`). Under noise the Sampson distance biases the superparaboloid towards
      a cone (e1 at its bound 2 on 6 of the 9 failed noisy bowls of :data:`PARTIAL_VIEW`); the
      profile distance does not (noisy bowls 0.82 -> 0.96 there, 0.84 -> 0.98 with the
      defaults; ToolWeb's segments with a relative fit score below 0.1 87.3% -> 90.3%). It is
      not the default (2026-12-23, session 29): projection on ToolWeb's 113 tools came out no
      better (accuracy -0.03, 95% interval -0.06 to -0.00, with the shipped thresholds; -0.03,
      -0.06 to 0.01, with thresholds recalibrated on each fitter's extraction) and the fit
      5-10% slower, against a speed goal the defaults meet by less.
    extent: how scales are capped by the data (see :func:`_limit_extent`): ``"span"``
      (default, the paper's bounding-box bound) or ``"radius"`` (for partial views).
      On ToolWeb segments the defaults gave the lowest fit scores; for partial views
      of whole shapes use :data:`PARTIAL_VIEW`.
    select: how the coarse stage's start and the sub-fit are chosen: ``"symmetric"``
      (default, the paper's) ``D(P,S) + D(S,P)``, or ``"points"``: ``D(P,S)`` alone, which
      does not penalise surface where the cloud has no points (a partial view's hidden
      side); among the sub-fits it is measured to the tangent planes of the samples
      (:func:`_to_sample_planes`), as the nearest-sample distance's floor hid the exact fit,
      and each point's distance is capped (:data:`SELECT_TRUNCATION`) against outliers;
      of sub-fits within :data:`POINTS_WITHIN` of the lowest, one with far less surface away
      from the points (:data:`SURFACE_MARGIN`) is chosen. The reported ``fit_score`` is
      ``D(P,S) + D(S,P)`` either way.
    subfits: which of :data:`SUBFITS` to run and choose from (the others are skipped
      and reported with score inf); the plain fit always runs, as the others start from it.
    similarity: the plain fit's fine stage also starts from the chosen coarse start's
      "similar" SQ of the other basin (:func:`_e2_dual`: cross-section exponent ``e2 -> 2 - e2``,
      turned 45 degrees about z; EMS's similarity candidates, Liu et al. 2022) and keeps the
      one with the lower mean squared residual. Twice the plain fine stage's work; on in
      :data:`PARTIAL_VIEW`, off by default (projection's fits are unchanged).
    multistart: more starts for the deformed sub-fits, against the local minima of partial
      views: the tapered sub-fit also tries each axis of the coarse stage's
      three starts (and of the similarity start's plain fit) as its tapering axis, and three
      boxes in a fitted quadric's eigenframe (:func:`._quadric.box_starts`) and their coarse
      plain fits (21 starts of one LM stage instead of 3); the bent one runs from four starts
      (:func:`_bend_starts`); the superparaboloid also starts from the axes of an
      algebraic quadric fit (:func:`._quadric.paraboloid_starts`) and runs its fine stage from
      the best PCA start, the best quadric start and the e2 dual of the better one, all three
      scored like sub-fits (:func:`_candidates`). On in :data:`PARTIAL_VIEW` (its partial views:
      tapered 0.74 -> 0.88, superparaboloid 0.54 -> 0.92; 1.7x its fit time; the bent starts
      0.74 -> 0.96 on bent ones, the box starts 0.86 -> 0.94 on tapered ones, each at a cost
      within the machine's noise), off by default.
    refit_beyond: 0 (default: off), or a second pass against outliers the sparse-point filter
      keeps (20% of a cloud around its centre are dense enough to pass it, and pull a fit):
      the inliers farther from the first fit's surface than ``refit_beyond`` robust standard
      deviations of the inliers' distances to it (and than one sample spacing) are set aside as
      well (:func:`_set_aside`) and the cloud is fitted again without them. A cloud with none
      to set aside keeps its first fit (the host wrappers do not refit it). On in
      :data:`ANY_VIEW`'s refit (:data:`REFIT_BEYOND`), off in :data:`PARTIAL_VIEW` (whose
      projection results were measured without it).
    draws: 1 (default), or how many times the solver runs on each cloud (phase 2 of
      :func:`fit_points`), each run on another random subset of the points for its LM and
      coarse stages and with its own surface samples (:func:`_solve_draws`); every run's
      slots are scored on all the points, and the best of a sub-fit's slots is that sub-fit
      (as with ``multistart``'s candidates); draw 0 is the one-draw run. A single run's fit
      depends on which 300 points the LM sees: on :data:`ANY_VIEW`'s refit, 2-8% of tapered
      partial views failed with one key and not with another. 2 in :data:`ANY_VIEW`'s refit
      (:data:`REFIT_DRAWS`), 1 elsewhere. ``draws`` times the solver's and the scores' work.
    dtype: solver precision of the host wrappers. float32 measured as accurate as
      float64 on the synthetic benchmark (clouds are centred and scaled to unit size
      first) and 2-2.5x faster; :func:`fit_points` itself runs in its input's dtype.
    """

    n_points: int = 1000
    n_lm_points: int = 300
    n_coarse_points: int = 100
    n_coarse_stages: int = 2
    n_stages: int = 3
    n_inner: int = 6
    n_refine_stages: int = 3
    robust: bool = True
    cost: str = "solina"
    paraboloid_distance: str = "sampson"
    extent: str = "span"
    subfits: tuple[str, ...] = SUBFITS
    dtype: str = "float32"
    select: str = "symmetric"
    similarity: bool = False
    multistart: bool = False
    refit_beyond: float = 0.0
    draws: int = 1

    def check(self) -> "FitConfig":
        """``self``, or a ValueError naming the bad field (a typo must not silently
        select another variant)."""
        for field, allowed in (("cost", ("solina", "radial")), ("paraboloid_distance", PARABOLOID_DISTANCES),
                               ("extent", ("span", "radius")),
                               ("select", ("symmetric", "points")), ("dtype", ("float32", "float64"))):
            if getattr(self, field) not in allowed:
                raise ValueError(f"FitConfig.{field} must be one of {allowed}, got {getattr(self, field)!r}")
        if not (np.isfinite(self.refit_beyond) and self.refit_beyond >= 0):
            raise ValueError(f"FitConfig.refit_beyond must be 0 (off) or a positive number, got {self.refit_beyond!r}")
        if not (isinstance(self.draws, (int, np.integer)) and not isinstance(self.draws, bool) and self.draws >= 1):
            raise ValueError(f"FitConfig.draws must be a whole number of at least 1, got {self.draws!r}")
        bad = [s for s in self.subfits if s not in SUBFITS]
        if bad or "plain" not in self.subfits:
            raise ValueError(f"FitConfig.subfits must include 'plain' and only names of {SUBFITS}, got {self.subfits}")
        return self


#: Settings for partial views of whole shapes (one side of an object, a single depth
#: image): scales may exceed the data's radius, the radial distance as the cost, and
#: the sub-fit chosen by ``D(P,S)`` alone. On the synthetic partial views of
#: ``benchmarks/fit_accuracy.py`` (the 60% of points nearest a random surface point)
#: this raised the success rate from the defaults' 0.08 to 0.88 on plain shapes, 0.04 to
#: 0.68 on tapered and 0.00 to 0.40 on bent ones; the similarity start (``similarity=True``,
#: 2026-12-17) then 0.88 to 0.94 on plain partial views and 0.96 to 1.00 with 20% outliers;
#: choosing the sub-fit by the distance to the samples' tangent planes (:func:`_select`)
#: then 0.94 to 1.00 on plain, 0.68 to 0.74 on tapered and 0.40 to 0.60 on bent partial views;
#: more starts (``multistart=True``, 2026-12-22) then 0.74 to 0.88 on tapered and 0.54 to 0.92 on
#: superparaboloid partial views; scales up to :data:`RADIUS_SLACK` = 2 (not 1.2) times the
#: radius, four bent starts and the capped selection distance (:data:`SELECT_TRUNCATION`), the
#: same day, then 0.60 to 0.96 on bent and 0.92 to 0.98 on superparaboloid partial views and
#: 0.72 to 0.90 on superparaboloids with 20% outliers; the tapered sub-fit's box starts in a
#: quadric's eigenframe (2026-12-23) then 0.86 to 0.94 on tapered partial views; the
#: superparaboloid's profile distance (``paraboloid_distance="profile"``, the same day) then
#: 0.82 to 0.96 on noisy superparaboloids, 0.90 to 0.96 with 20% outliers and 0.98 to 1.00 on
#: partial views.
PARTIAL_VIEW = FitConfig(cost="radial", paraboloid_distance="profile", extent="radius", select="points",
                         similarity=True, multistart=True)

#: The fit score of an exact fit to a clean, complete cloud (its sampling floor), in units of
#: ``sqrt(A)`` for a surface of area ``A``: ``FLOOR * (sqrt(1000 / K) + sqrt(1000 / n)) / 2``
#: for ``K`` surface samples (``FitConfig.n_points``) and ``n`` points (each side of the score,
#: ``D(P,S)`` and ``D(S,P)``, is about a constant times a sample's or a point's spacing).
#: Measured 2026-12-24 with the defaults on 30 clean clouds of each kind and 1000 / 400 / 150
#: points: medians 0.0285-0.0288 / 0.0287-0.0294 / 0.0284-0.0305, 95th percentiles at most
#: 0.035 (a few poor fits) but for 150-point superparaboloids (0.050).
FLOOR = 0.0287


def surface_areas(sqs: Superquadric) -> np.ndarray:
    """``(B,)`` surface areas (m^2) of a batch of SQs (any kinds; superparaboloids without
    their rim's cap), on the grid :data:`AREA_GRID`, in compiled chunks of :data:`AREA_CHUNKS`
    (the smallest that holds the batch, else the largest)."""
    leaves = jax.tree.map(np.asarray, sqs)
    B = int(np.shape(leaves.scale)[0])
    chunk = next((c for c in AREA_CHUNKS if c >= B), AREA_CHUNKS[-1])
    out = []
    for s0 in range(0, B, chunk):
        idx = np.minimum(np.arange(s0, s0 + chunk), B - 1)
        out.append(np.asarray(_areas_chunk(jax.tree.map(lambda v: v[idx], leaves)))[: B - s0])
    return np.concatenate(out)


#: SQs per compiled call of :func:`surface_areas`, and the grid of its areas (cells along the
#: profile, around z): 200 fitted SQs in 39 ms, within 1.6% of the areas on :data:`SCORE_GRID`
#: (106 ms; 2026-12-24). A chunk of 16 keeps a small batch's areas from costing 256 SQs' time.
AREA_CHUNKS = (16, 256)
AREA_GRID = (12, 24)


@jax.jit
def _areas_chunk(sqs: Superquadric) -> jax.Array:
    from ._sampling import _sample_uv_area

    return jax.vmap(lambda sq: _sample_uv_area(sq, jax.random.key(0), 1, AREA_GRID)[1])(sqs)


def floor_multiple(fit_score, n_points, area, n_samples: int = 1000) -> np.ndarray:
    """``fit_score`` (m) over the sampling floor (:data:`FLOOR`) of a fitted surface of ``area``
    (m^2) with ``n_points`` points: about 1 for an exact fit to a clean full view, more for a
    partial view (the fit's hidden side is far from every point), noise, outliers or a bad
    fit. Array arguments broadcast."""
    n = np.maximum(np.asarray(n_points, float), 1.0)
    floor = FLOOR * np.sqrt(np.asarray(area, float)) * (np.sqrt(1000.0 / n_samples) + np.sqrt(1000.0 / n)) / 2
    return np.asarray(fit_score, float) / np.maximum(floor, 1e-300)


#: :attr:`FitConfig.refit_beyond` of :data:`ANY_VIEW`'s refit (:data:`PARTIAL_VIEW` with it): the
#: inliers farther from the first fit than 5 robust standard deviations (and one sample spacing)
#: are set aside, and the cloud fitted again. On ``benchmarks/fit_accuracy.py``'s clouds
#: (2026-12-24, session 37; docs/RESULTS.md, "A second pass against outliers"), ``ANY_VIEW``'s
#: bent shapes with 20% outliers 0.98 -> 1.00 and superparaboloids 0.96 -> 0.98, every other
#: cell unchanged; on the fresh draw (``--seed 1``, ``PARTIAL_VIEW`` against it) plain outliers
#: 0.98 -> 1.00 and bent partial views 0.84 -> 0.86, none lost.
REFIT_BEYOND = 5.0

#: :attr:`FitConfig.draws` of :data:`ANY_VIEW`'s refit: its solver runs twice on each cloud it
#: refits, on two random subsets of the points, and each sub-fit is the better draw's. On
#: ``benchmarks/fit_accuracy.py``'s clouds (2026-12-25, session 38; docs/RESULTS.md, "Two draws
#: in ANY_VIEW's refit") tapered partial views 0.94 -> 0.98, tapered noise 0.96 -> 0.98,
#: superparaboloids with noise 0.96 -> 1.00 and with outliers 0.98 -> 1.00, bent partial views
#: 0.96 -> 0.94 (all three failures fit the view as well as the true shape); on the fresh draw
#: (``--seed 1``) partial views 0.92 / 0.86 / 0.90 -> 0.98 / 0.90 / 0.94 (tapered / bent /
#: superparaboloid) and noisy superparaboloids 0.98 -> 0.94 (closed shapes chosen for bowls).
#: Refitted clouds cost about twice as much.
REFIT_DRAWS = 2


class Fallback(NamedTuple):
    """Fit every cloud with ``first``, then refit with ``then`` those whose first fit scores
    above ``above`` times its sampling floor (:func:`floor_multiple`), and report the refit.

    :data:`ANY_VIEW` (the defaults, then :data:`PARTIAL_VIEW` with its second pass against
    outliers, :data:`REFIT_BEYOND`, and two draws, :data:`REFIT_DRAWS`) is for clouds that may be full
    or partial views, clean or not: a clean full view costs the defaults' time, any other
    cloud both fits'. ``above`` = 1.08 was chosen on ``benchmarks/fit_accuracy.py``'s clouds at
    ``--seed 1`` (2026-12-24; its generated sets, and the shared plain clouds with another key),
    where the defaults' floor multiples were 0.97-1.04 on clean clouds (5th-95th percentiles,
    each kind), 1.18-3.85 on partial views, 1.00-1.86 with +-5% noise and 2.3-10 with 20%
    outliers: it refitted 2 of the 200 clean clouds and did as well as the better of the two
    configurations in every cell; 1.05 did too, 1.03 refitted 12 clean clouds, 1.10 and 1.15
    lost one and two partial views.
    """

    first: FitConfig = FitConfig()
    then: FitConfig = PARTIAL_VIEW._replace(refit_beyond=REFIT_BEYOND, draws=REFIT_DRAWS)
    above: float = 1.08

    def check(self) -> "Fallback":
        """``self``, or a ValueError naming the bad field."""
        if not (isinstance(self.first, FitConfig) and isinstance(self.then, FitConfig)):
            raise ValueError("Fallback.first and Fallback.then must be FitConfig")
        if not np.isfinite(self.above) or self.above <= 0:
            raise ValueError(f"Fallback.above must be a positive number, got {self.above!r}")
        self.first.check()
        self.then.check()
        return self

    def to_refit(self, first: "FitResult") -> np.ndarray:
        """``(B,)`` bool: which clouds of ``first`` (a batched fit with :attr:`first`) are
        refitted with :attr:`then` (floor multiple above :attr:`above`)."""
        area = surface_areas(first.sq)
        return floor_multiple(first.fit_score, first.n_points, area, self.first.n_points) > self.above


#: The defaults, and :data:`PARTIAL_VIEW` with a second pass against outliers
#: (:data:`REFIT_BEYOND`) and two draws (:data:`REFIT_DRAWS`) for the clouds they fit badly
#: (:class:`Fallback`).
ANY_VIEW = Fallback()


class FitResult(NamedTuple):
    """Result of fitting one cloud (a batch adds a leading axis to every field)."""

    sq: Superquadric  # the selected fit, cloud frame
    fit_score: jax.Array  # () D(P,S) + D(S,P) in metres (lower is better)
    sub_sqs: Superquadric  # (4,) the best fit of each sub-fit (order of SUBFITS)
    sub_scores: jax.Array  # (4,) their scores (m)
    subfit: jax.Array  # () index into SUBFITS of the selected one
    n_points: jax.Array  # () points of the cloud used


jax.export.register_namedtuple_serialization(FitResult, serialized_name="ptool_jax.FitResult")


# ----------------------------------------------------------------------------- geometry

_PERMS = np.array(
    [
        [[0, 0, 1], [1, 0, 0], [0, 1, 0]],  # local z -> PCA axis 0 (the longest)
        [[0, 1, 0], [0, 0, 1], [1, 0, 0]],  # local z -> PCA axis 1
        [[1, 0, 0], [0, 1, 0], [0, 0, 1]],  # local z -> PCA axis 2 (the shortest)
    ],
    dtype=np.float64,
)  # columns: where local x, y, z go
_FLIP = np.diag([1.0, -1.0, -1.0])  # local z -> -z (rotation by pi about local x)


def _unpack(x: jax.Array):
    return jnp.exp(x[_LOGA]), x[_E], x[_K], x[_B]


def _residual_functions(variant: str, config: FitConfig):
    """``(residual_fn(x, R0, qT), jacobian_fn(x, R0, qT))`` of a sub-fit's LM (points ``qT``
    ``(3, M)``, :mod:`._residuals`; :attr:`FitConfig.cost` for the superellipsoids,
    :attr:`FitConfig.paraboloid_distance` for the superparaboloid)."""
    free = _FREE[variant]
    if variant == "paraboloid":
        d = config.paraboloid_distance
        return (partial(paraboloid_residuals, distance=d), partial(paraboloid_jacobian, free=free, distance=d))
    return (partial(ellipsoid_residuals, variant=variant, cost=config.cost),
            partial(ellipsoid_jacobian, free=free, variant=variant, cost=config.cost))


#: Points within this many robust spreads (1.4826 MAD) of a superparaboloid's surface, or
#: within ``RIM_FLOOR`` (normalised units: the cloud's half-size is 1), set its rim.
RIM_SPREADS = 3.0
RIM_FLOOR = 0.02
#: The rim is set this many robust spreads below the highest such point: with noise, the
#: highest near-surface point lies above the true rim by about the noise's reach (1.35
#: spreads for uniform noise), and the rim invariance then grows the whole bowl.
RIM_NOISE = 1.5


def _truncate_rim(x: jax.Array, R0: jax.Array, qT: jax.Array, w: jax.Array) -> jax.Array:
    """Move a superparaboloid's rim to the highest data point on its surface without
    changing the surface.

    ``(x/a1)^(2/e1) = z/a3`` is invariant under ``a3 -> s a3, a1,a2 -> s^(e1/2) a1,a2``.
    Only points near the surface (by their Sampson distance) count: an outlier above
    the bowl that survived the sparse-point filter used to lift the rim to itself and
    add surface where there is no data. The rim goes :data:`RIM_NOISE` robust spreads
    below the highest of them (noisy clouds overshoot; nothing changes on clean ones).
    """
    a, e, _, _ = _unpack(x)
    p = local_points(x, R0, qT)
    z = p[2]
    r = jnp.abs(paraboloid_local(p, x, rim=False, distance="sampson"))
    spread = 1.4826 * weighted_median(r, w)
    near = (w > 0) & (r <= jnp.maximum(RIM_SPREADS * spread, RIM_FLOOR))
    zmax = jnp.max(jnp.where(near, z, -jnp.inf)) - RIM_NOISE * spread
    s = jnp.clip(zmax / a[2], 0.1, 10.0)
    la = x[_LOGA] + jnp.log(s) * jnp.array([e[0] / 2, e[0] / 2, 1.0])
    return x.at[_LOGA].set(la)


# ----------------------------------------------------------------------------- scoring


def _symmetric_from(p_to_s: jax.Array, s_to_p2: jax.Array, w: jax.Array) -> jax.Array:
    """``D(P,S) + D(S,P)`` from each point's distance to its nearest sample ``p_to_s`` ``(N,)``
    (averaged over the points with ``w > 0``) and each sample's squared distance to its
    nearest such point ``s_to_p2`` ``(K,)`` (:func:`nearest` with the column mask ``w``)."""
    return _mean_over(p_to_s, w) + jnp.mean(jnp.sqrt(s_to_p2))


def _mean_over(v: jax.Array, w: jax.Array) -> jax.Array:
    """Mean of ``v`` over the entries with ``w > 0`` (0 if none)."""
    return jnp.sum(jnp.where(w > 0, v, 0.0)) / jnp.maximum(jnp.sum(w > 0), 1)


def symmetric_distance(P: jax.Array, mask: jax.Array, S: jax.Array) -> jax.Array:
    """``D(P, S) + D(S, P)``: the mean nearest-neighbour distances both ways (units of P).

    Args:
      P: ``(N, 3)`` cloud; ``mask`` ``(N,)`` marks its valid points.
      S: ``(K, 3)`` surface sample.
    """
    row, _, (col,) = nearest(P, S, [mask])
    return _symmetric_from(jnp.sqrt(row), col, mask)


#: The tangential offset from its nearest sample that :func:`_to_sample_planes` takes as lying on
#: the sample's patch, in units of ``sqrt(area / samples)``, the side of one sample's share.
PATCH_RADIUS = 0.7


def _to_sample_planes(P: jax.Array, j: jax.Array, S: jax.Array, N: jax.Array, spacing: jax.Array) -> jax.Array:
    """``(N,)`` each point's distance to the sampled surface through its nearest sample
    (index ``j`` ``(N,)`` into ``S``): to that sample's tangent plane (normals ``N`` ``(K, 3)``),
    plus how far the point lies along the plane beyond ``PATCH_RADIUS * spacing`` (an open
    rim's plane does not extend).

    Unlike the distance to the nearest sample, it has no floor of about half the sample
    spacing (~2 mm on 1000 samples of a 5 cm part), which hid the difference between an
    exact fit and a wrong one of a partial view."""
    diff = P - S[j]
    dn = jnp.abs(jnp.sum(diff * N[j], axis=1))
    along = jnp.sqrt(jnp.maximum(jnp.sum(diff * diff, axis=1) - dn * dn, 0.0))
    return jnp.sqrt(dn * dn + jnp.maximum(along - PATCH_RADIUS * spacing, 0.0) ** 2)


def _plane_distances(P: jax.Array, mask: jax.Array, S: jax.Array, N: jax.Array,
                     spacing: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One blocked pass over the distances of ``P`` ``(N, 3)`` to a surface sample ``S`` ``(K, 3)``
    (normals ``N``, ``spacing`` its side): each point's squared distance to its nearest sample
    ``(N,)``, each sample's to its nearest valid point (``mask``) ``(K,)``, and each point's
    :func:`_to_sample_planes` distance ``(N,)``."""
    row, j, (col,) = nearest(P, S, [mask], argmin=True)
    return row, col, _to_sample_planes(P, j, S, N, spacing)


def point_distances(sq: Superquadric, P: jax.Array, mask: jax.Array, key: jax.Array,
                    n: int) -> tuple[jax.Array, jax.Array]:
    """``(N,)`` each point of ``P`` ``(N, 3)``'s distance to ``sq``'s surface (any kind and
    deformation), through ``n`` samples drawn with ``key`` (:func:`_plane_distances`), and ``()``
    the samples' spacing ``sqrt(area / n)`` (units of ``P``)."""
    S, N, area = _sample_points_normals(sq, key, n, SCORE_GRID, None)
    spacing = jnp.sqrt(area / n)
    return _plane_distances(P, mask, S, N, spacing)[2], spacing


#: With ``select="points"``, each point's distance in the selection score is capped at this
#: fraction of the inliers' RMS radius (:func:`_truncation`), as in MSAC: outliers that the
#: sparse-point filter keeps (20% around the centre are dense enough) otherwise chose a
#: closed superellipsoid grown through them over the exact superparaboloid (8 of the 12
#: failed superparaboloids with 20% outliers in ``PARTIAL_VIEW``, 2026-12-22). 0.1 and 0.2:
#: those 0.76 -> 0.90, every other cell of ``PARTIAL_VIEW``'s row unchanged; 0.05: 0.90, and
#: noisy superparaboloids 0.82 -> 0.84 but noisy tapered shapes 0.96 -> 0.94.
SELECT_TRUNCATION = 0.1


def _truncation(P: jax.Array, inliers: jax.Array) -> jax.Array:
    """``()`` :data:`SELECT_TRUNCATION` times the RMS distance of the inliers of ``P`` ``(N, 3)``
    from their centroid (units of ``P``)."""
    w = (inliers > 0).astype(P.dtype)
    n = jnp.maximum(jnp.sum(w), 1.0)
    c = jnp.sum(w[:, None] * P, axis=0) / n
    return SELECT_TRUNCATION * jnp.sqrt(jnp.sum(w * jnp.sum((P - c) ** 2, axis=1)) / n)


def _scores(P: jax.Array, mask: jax.Array, inliers: jax.Array, S: jax.Array,
            select: str = "symmetric", normals: jax.Array | None = None,
            spacing: jax.Array | None = None, cap: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """:func:`symmetric_distance` on all valid points, and the selection score on the
    ``inliers`` only (``select`` of :class:`FitConfig`: ``D(P,S) + D(S,P)``, or with
    ``"points"`` the mean of :func:`_to_sample_planes`, each capped at ``cap`` (m; None: not
    capped), ``normals`` and ``spacing`` of the sample ``S`` needed), from one blocked pass
    over the distances (:func:`nearest`)."""
    if select == "points":
        row, col, d = _plane_distances(P, mask, S, normals, spacing)
        if cap is not None:
            d = jnp.minimum(d, cap)
        return _symmetric_from(jnp.sqrt(row), col, mask), _mean_over(d, inliers)
    row, _, (col_in,) = nearest(P, S, [inliers])
    col = jnp.minimum(col_in, _to_outliers(P, mask, inliers, S))
    p_to_s = jnp.sqrt(row)
    return _symmetric_from(p_to_s, col, mask), _symmetric_from(p_to_s, col_in, inliers)


#: At most this many outliers (valid points that are not inliers) get their own small distance
#: matrix in :func:`_to_outliers`; more take the whole cloud's.
MAX_OUTLIERS = 32


def _to_outliers(P: jax.Array, mask: jax.Array, inliers: jax.Array, S: jax.Array) -> jax.Array:
    """``(K,)`` each sample's squared distance to its nearest outlier (a valid point of ``P``
    ``(N, 3)`` that is not an inlier; :data:`~._nearest.FAR` or more if there is none).

    With the inliers' minima, the minima over all valid points are ``min(inliers, outliers)``,
    without a second pass over the ``(N, K)`` distances: the outlier filter sets aside a few
    points, if any (:func:`_sparse_point_filter`), so they are gathered into
    :data:`MAX_OUTLIERS` rows; a cloud with more takes the full pass. Both branches give the
    same values (``lax.cond``: under ``lax.map`` only one runs). The four sub-fit scores of a
    cloud: 2.14 -> 1.61 ms (2026-12-22, one core, blocks of 16 clouds, interleaved)."""
    out = (mask > 0) & (inliers <= 0)
    n_out = jnp.sum(out)
    k = min(MAX_OUTLIERS, P.shape[0])

    def few():
        idx = valid_first(out)[:k]
        Q = jnp.where((jnp.arange(k) < n_out)[:, None], P[idx], jnp.asarray(FAR_POINT, P.dtype))
        return nearest(S, Q)[0]

    return jax.lax.cond(n_out <= k, few, lambda: nearest(P, S, [out.astype(P.dtype)])[2][0])


def _rim_side(q: jax.Array, w: jax.Array, k: jax.Array) -> jax.Array:
    """+1 if the cloud is wider (mean squared distance from axis ``k``) on its + side."""
    lateral = jnp.sum(q * q, 1) - q[:, k] ** 2
    up = (q[:, k] > 0) & (w > 0)
    down = (q[:, k] <= 0) & (w > 0)
    mean = lambda sel: jnp.sum(jnp.where(sel, lateral, 0.0)) / jnp.maximum(jnp.sum(sel), 1)  # noqa: E731
    return jnp.sign(mean(up) - mean(down) + 1e-12)


def _trimmed_cost(r: jax.Array, w: jax.Array, keep: float = 0.7) -> jax.Array:
    """Mean of the smallest ``keep`` fraction of squared residuals (comparable across starts)."""
    n = jnp.sum(w > 0)
    k = jnp.maximum(jnp.floor(keep * n).astype(jnp.int32), 1)
    srt = smallest(jnp.where(w > 0, r * r, jnp.inf), int(np.floor(keep * r.shape[0])) + 1)
    return jnp.sum(jnp.where(jnp.arange(srt.shape[0]) < k, srt, 0.0)) / k


# ----------------------------------------------------------------------------- the fit


def _to_sq(x, R0, kind, V, mu, L) -> Superquadric:
    """Solver parameters (normalised PCA frame) -> a Superquadric in the cloud frame."""
    a, e, tp, kap = _unpack(x)
    R = V @ R0 @ rotvec_to_matrix(x[_W])
    kap_m = kap / L
    bent = jnp.abs(kap) > 1e-6
    return Superquadric(
        scale=a * L,
        shape=e,
        euler_zyz=matrix_to_euler_zyz(R),
        centre=mu + V @ (x[_T] * L),
        taper=jnp.where(kind == SUPERPARABOLOID, 0.0, tp),
        bend=jnp.where(bent & (kind != SUPERPARABOLOID), 1.0 / jnp.where(bent, kap_m, 1.0), 0.0),
        kind=jnp.asarray(kind, jnp.int32),
    )


def _sparse_point_filter(points: jax.Array, mask: jax.Array, factor: float = 3.0) -> jax.Array:
    """Mask of points whose nearest neighbour is closer than ``factor`` x the median
    nearest-neighbour distance: drops isolated outliers and keeps the surface points
    of a reasonably sampled cloud (a cheap statistical outlier filter, once per cloud)."""
    # masked points moved far away: never a point's nearest neighbour
    others = jnp.where(mask[:, None] > 0, points, jnp.asarray(FAR_POINT, points.dtype))
    nn = jnp.sqrt(nearest(points, others, exclude_self=True)[0])
    valid = mask > 0
    med = masked_quantile(nn, valid, 0.5)
    return (valid & (nn <= factor * med)).astype(points.dtype)


def _pca_frame(points: jax.Array, mask: jax.Array):
    w = mask.astype(points.dtype)
    n = jnp.maximum(jnp.sum(w), 1.0)
    mu = jnp.sum(points * w[:, None], 0) / n
    d = (points - mu) * w[:, None]
    C = d.T @ d / n
    _, V = jnp.linalg.eigh(C)
    V = V[:, ::-1]
    V = V.at[:, 2].multiply(jnp.sign(jnp.linalg.det(V)))
    q = (points - mu) @ V
    valid = mask > 0
    lo = jnp.stack([masked_quantile(q[:, i], valid, 0.02) for i in range(3)])
    hi = jnp.stack([masked_quantile(q[:, i], valid, 0.98) for i in range(3)])
    half = jnp.maximum(0.5 * (hi - lo), 1e-9)
    L = jnp.max(half)
    centre = 0.5 * (hi + lo)
    # re-centre on the robust box centre so the normalised cloud sits in [-1, 1]
    mu = mu + V @ centre
    return mu, V, L, (q - centre) / L, half / L


def _bounds(dtype):
    lo = np.full(_NPAR, -np.inf)
    hi = np.full(_NPAR, np.inf)
    lo[_LOGA], hi[_LOGA] = np.log(0.01), np.log(3.0)
    lo[_E], hi[_E] = 0.1, 2.0
    lo[_W], hi[_W] = -4.0, 4.0
    lo[_T], hi[_T] = -2.0, 2.0
    lo[_K], hi[_K] = -1.0, 1.0
    lo[_B], hi[_B] = -1.5, 1.5
    return jnp.asarray(lo, dtype), jnp.asarray(hi, dtype)


def _limit_bending(x: jax.Array) -> jax.Array:
    """Keep the bending centre outside the cross-section: |kappa| a1 <= 0.9."""
    amax = jnp.exp(x[0])
    kmax = 0.9 / amax
    return x.at[_B].set(jnp.clip(x[_B], -kmax, kmax))


#: Scales are capped at this factor of the data's half-span along the SQ's own axes
#: (the paper bounds them to 80-120% of the bounding box): on an open segment, such as
#: a handle cut out of a tool, nothing else in the cost stops an axis from growing.
EXTENT_SLACK = 1.2
#: The factor for ``extent="radius"`` (partial views), of the largest distance from the SQ's
#: centre plane: a 60% view of a rod's middle reaches about 0.6 of its half-length, so 1.2
#: held a bent rod's a3 short of the truth (14 of the 20 failed bent partial views of
#: ``benchmarks/fit_accuracy.py``, 2026-12-22). 2.0: bent partial views 0.60 -> 0.74,
#: superparaboloid 0.92 -> 0.98, tapered 0.88 -> 0.86, the rest of ``PARTIAL_VIEW``'s row
#: unchanged; 1.6: 0.72 / 0.96 / 0.86; 2.5 and 3.0 lost clean bent shapes (0.98, 0.94).
RADIUS_SLACK = 2.0


def _limit_extent(x: jax.Array, R0: jax.Array, qT: jax.Array, w: jax.Array, variant: str, mode: str) -> jax.Array:
    """Project scales onto ``a_i <= slack * extent of the points along axis i``, in the
    SQ's canonical frame. ``mode="span"``: the extent is half the points' span (the paper's
    bound, right for segments and seeded clouds; slack :data:`EXTENT_SLACK`); ``"radius"``:
    the largest distance from the SQ's centre plane, with slack :data:`RADIUS_SLACK` (an SQ
    larger than the data, as a partial view needs).
    For x and y of a superparaboloid it is always the largest distance from its axis.
    ``qT`` ``(3, M)`` are the points, ``w`` ``(M,)`` their weights, ``variant`` the sub-fit
    (:data:`SUBFITS`; its own deformation is undone)."""
    x = _limit_bending(x)
    p = undeform(local_points(x, R0, qT), x, variant)  # (3, M)
    hi = jnp.max(jnp.where(w > 0, p, -jnp.inf), axis=1)
    lo = jnp.min(jnp.where(w > 0, p, jnp.inf), axis=1)
    paraboloid = variant == "paraboloid"
    if paraboloid or mode == "radius":
        span = jnp.maximum(hi, -lo)
    else:
        span = 0.5 * (hi - lo)
    slack = RADIUS_SLACK if mode == "radius" else EXTENT_SLACK
    cap = jnp.log(jnp.maximum(slack * span, 1e-6))
    la = jnp.minimum(x[_LOGA], cap)
    if paraboloid:  # a3 is set from the data by _truncate_rim
        la = la.at[2].set(x[_LOGA][2])
    return x.at[_LOGA].set(la)


_FREE = {
    "plain": np.array([1] * 11 + [0, 0, 0], np.float64),
    "tapered": np.array([1] * 11 + [1, 1, 0], np.float64),
    "bent": np.array([1] * 11 + [0, 0, 1], np.float64),
    "paraboloid": np.array([1] * 11 + [0, 0, 0], np.float64),
}


def _longest_axis_on_z(x: jax.Array, R0: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The same SQ with its local axes relabelled so that its largest scale is along z."""
    return _axis_on_z(x, R0, jnp.argmax(x[_LOGA]))


def _bend_init(x: jax.Array, R0: jax.Array, q: jax.Array, w: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Start a bent fit from a plain one (z = its longest axis) with the data's own bending.

    A bent axis is ``lateral(z) ~ c + kappa z^2 / 2`` near its centre: a weighted least
    squares fit of the points' lateral coordinates against ``z^2`` gives the bending
    direction (the frame is turned about z so it is +x), the curvature and the offset of
    the axis from the plain fit's centre.
    """
    R = R0 @ rotvec_to_matrix(x[_W])
    p = (q - x[_T]) @ R
    ww = (w > 0).astype(q.dtype)
    n = jnp.maximum(jnp.sum(ww), 1.0)
    mean = lambda v: jnp.sum(ww * v) / n  # noqa: E731
    u = p[:, 2] ** 2 - mean(p[:, 2] ** 2)
    uu = jnp.maximum(mean(u * u), 1e-12)
    beta = jnp.stack([mean(u * p[:, 0]), mean(u * p[:, 1])]) / uu
    off = jnp.stack([mean(p[:, 0]), mean(p[:, 1])]) - beta * mean(p[:, 2] ** 2)
    phi = jnp.arctan2(beta[1], beta[0])
    kappa = 2.0 * jnp.sqrt(jnp.sum(beta * beta))
    Rz = rot_z(phi)
    # lateral half-sizes around the bent axis instead of around the plain fit's straight one
    lat = p[:, :2] - off - jnp.outer(p[:, 2] ** 2, beta)
    lat = lat @ Rz[:2, :2]
    half = jnp.max(jnp.where(ww[:, None] > 0, jnp.abs(lat), 0.0), axis=0)
    la = x[_LOGA].at[0:2].set(jnp.log(jnp.maximum(jnp.minimum(half, jnp.exp(x[_LOGA][0:2])), 1e-3)))
    t = x[_T] + R[:, :2] @ off
    x = x.at[_W].set(0.0).at[_T].set(t).at[_LOGA].set(la).at[_B].set(kappa)
    return _limit_bending(x), R @ Rz


def _e2_dual(x: jax.Array, R0: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A start in the other basin of a cross-section's shape (EMS's "similarity candidate").

    A superellipse with exponent ``e2`` and half-axis ``a`` reaches ``a 2^((1 - e2)/2)`` along
    its diagonals; turned 45 degrees about z, the one with exponent ``2 - e2`` and that
    half-axis is close to it (a square and a diamond), but LM cannot get from one to the
    other: ``e2`` would have to pass 1 (a circle) while the frame turns. The start has
    ``a1 = a2`` (their mean, scaled so); applied twice it gives back the same cross-section
    (turned 90 degrees) when ``a1 = a2``.
    """
    R = R0 @ rotvec_to_matrix(x[_W])
    a, e = jnp.exp(x[_LOGA]), x[_E]
    s = 2.0 ** (0.5 * (1.0 - e[1]))
    la = jnp.log(0.5 * (a[0] + a[1]) * s)
    x = x.at[_LOGA].set(x[_LOGA].at[0].set(la).at[1].set(la)).at[_E].set(e.at[1].set(2.0 - e[1])).at[_W].set(0.0)
    return x, R @ rot_z(jnp.asarray(np.pi / 4, x.dtype))


def _bend_starts(x: jax.Array, R0: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(4, 14)``, ``(4, 3, 3)``: a bent start (:func:`_bend_init`) and three alternatives in
    the basins LM cannot reach from it (``FitConfig.multistart``): turned 90 degrees about z
    (bending along the other cross-section axis; ``a1, a2`` swapped), its :func:`_e2_dual`, and
    the cross-section's other basin in place (``e2 -> 2 - e2``, ``a1 = a2`` their geometric mean;
    the bending plane kept). On the 50 bent partial views of ``benchmarks/fit_accuracy.py``
    (2026-12-22) the fit from the plain fit's own bending had the cross-section's axes swapped
    on 5 of the 13 failures and the other basin of ``e2`` on 3: with the turned start alone
    0.74 -> 0.88, with the e2 dual as well 0.94, all four 0.96 (the other two are views of a
    rod's middle that a shorter rod fits as exactly)."""
    turned = x.at[_LOGA].set(x[_LOGA][jnp.array([1, 0, 2])])
    la = jnp.mean(x[_LOGA][:2])
    flipped = x.at[_E].set(x[_E].at[1].set(2.0 - x[_E][1])).at[_LOGA].set(x[_LOGA].at[0:2].set(la))
    xd, Rd = _e2_dual(x, R0)
    xs = jnp.stack([x, turned, xd, flipped])
    Rs = jnp.stack([R0, R0 @ rot_z(jnp.asarray(np.pi / 2, x.dtype)), Rd, R0])
    return xs, Rs


def _axis_on_z(x: jax.Array, R0: jax.Array, k: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The same SQ with its local axes relabelled (cyclically) so that its axis ``k`` is z."""
    R = R0 @ rotvec_to_matrix(x[_W])
    perms = jnp.asarray(_PERMS, x.dtype)  # _PERMS[k] sends local z to old axis k
    order = jnp.array([[1, 2, 0], [2, 0, 1], [0, 1, 2]])[k]
    return x.at[_LOGA].set(x[_LOGA][order]).at[_W].set(0.0), R @ perms[k]


def _start_vectors(t: jax.Array, log_a: jax.Array) -> jax.Array:
    """``(k, 14)`` solver starts at centres ``t`` ``(k, 3)`` with log scales ``log_a`` ``(k, 3)``,
    ``e1 = e2 = 1`` and nothing else (no rotation after the start frame, no deformation)."""
    x = jnp.zeros((t.shape[0], _NPAR), t.dtype)
    return x.at[:, _LOGA].set(log_a).at[:, _E].set(1.0).at[:, _T].set(t)


def _init(half, R0, kind, e_init):
    """Initial parameters for an axis assignment ``R0``: box-sized, centred, a 'shape' start."""
    ext = jnp.abs(R0.T) @ half  # half-extents along local x, y, z
    x = jnp.zeros(_NPAR, half.dtype)
    if kind == SUPERPARABOLOID:
        # apex at the bottom of the box along local z, rim at its top
        a = jnp.stack([ext[0], ext[1], 2.0 * ext[2]])
        x = x.at[_T].set(-(R0[:, 2]) * ext[2])
    else:
        a = ext
    x = x.at[_LOGA].set(jnp.log(jnp.maximum(a, 0.02)))
    return x.at[_E].set(jnp.asarray(e_init, half.dtype))


class _Solved(NamedTuple):
    """The solver's output for one cloud, before scoring (internal)."""

    sqs: Superquadric  # (S,) the fit in each slot (_slot_variants: the 4 sub-fits, then candidates)
    keys: jax.Array  # (S,) PRNG keys of their surface samples for the scores


def _candidates(config: FitConfig) -> tuple[int, ...]:
    """The sub-fit (index into :data:`SUBFITS`) of each candidate that ``multistart`` adds to the
    four sub-fits' slots; they are scored like the sub-fits, and the best of a sub-fit's slots by
    the selection score is that sub-fit: two superparaboloids, from the best quadric start and
    from the e2 dual of the better of the two coarse winners. (A bent candidate from the
    similarity start's plain fit gained one of 50 bent partial views, 0.60 -> 0.62, for a
    third more bent work and a score: not added.)"""
    return (3, 3) if config.multistart and "paraboloid" in config.subfits else ()


def _slot_subfits(config: FitConfig, all_draws: bool = True) -> tuple[int, ...]:
    """The sub-fit (index into :data:`SUBFITS`) whose candidate each solver slot holds: the 4
    sub-fits, then :func:`_candidates`; with ``config.draws``, these slots once per draw
    (:func:`_solve_draws`; ``all_draws=False``: one draw's)."""
    return ((0, 1, 2, 3) + _candidates(config)) * (config.draws if all_draws else 1)


def _slot_variants(config: FitConfig, all_draws: bool = True) -> tuple[str, ...]:
    """What the SQ in each solver slot is (:func:`_slot_subfits`, by name; slot 3 is the plain
    fit again when the paraboloid sub-fit is skipped)."""
    names = SUBFITS[:3] + ("paraboloid" if "paraboloid" in config.subfits else "plain",)
    return tuple(names[j] for j in _slot_subfits(config, all_draws))


def _inliers(points: jax.Array, mask: jax.Array, config: FitConfig) -> jax.Array:
    """Phase 1 of :func:`fit_points`: the non-outlier mask ``(N,)`` (an ``(N, N)`` distance matrix)."""
    mask = mask.astype(points.dtype)
    return _sparse_point_filter(points, mask) if config.robust else mask


def _solve(points: jax.Array, inl: jax.Array, key: jax.Array, config: FitConfig) -> _Solved:
    """Phase 2 of :func:`fit_points`: the coarse and fine LM stages of all sub-fits.

    Works on at most ``config.n_lm_points`` points, so it batches well under ``vmap``."""
    dtype = points.dtype
    mu, V, L, q, half = _pca_frame(points, inl)
    q = (points - mu) @ V / L
    # valid rows first (stable order): the first m feed the LM, the first m0 the coarse stage
    order = valid_first(inl)
    m = min(config.n_lm_points, points.shape[0])
    m0 = min(config.n_coarse_points, m)
    q_lm, w_lm = q[order[:m]], inl[order[:m]]
    qT_lm = q_lm.T  # (3, m): the residuals work coordinate-major
    lo, hi = _bounds(dtype)

    def run(x0, R0, variant, n_pts, n_stages, robust_from, keep=0.7):
        resid, jac = _residual_functions(variant, config)
        qq, ww = qT_lm[:, :n_pts], w_lm[:n_pts]
        st = lm_minimise(
            lambda x: resid(x, R0, qq), x0, lo, hi, _FREE[variant], ww,
            n_stages=n_stages, n_inner=config.n_inner, robust=config.robust, robust_from=robust_from,
            project=lambda x: _limit_extent(x, R0, qq, ww, variant, config.extent),
            jacobian_fn=lambda x: jac(x, R0, qq),
        )
        return st.x, _trimmed_cost(st.r, ww, keep)

    def coarse_score(xs, Rs, kind):
        """The selection score (``config.select``: D(P,S) + D(S,P), or D(P,S) alone) of each
        start on the LM points: compares starts by geometry, which a (trimmed) residual cost
        does not (a sliver fitting part of the cloud scores well). With ``"points"`` the
        hidden side of a partial view is not penalised here either: scoring the starts
        symmetrically chose starts that hug the visible patch (measured on the synthetic
        partial views with :data:`PARTIAL_VIEW`: success 0.80 -> 0.88 on plain shapes)."""
        eye, zero, one = jnp.eye(3, dtype=dtype), jnp.zeros(3, dtype), jnp.asarray(1.0, dtype)

        def sample(x, R, k):
            return _sample_points(_to_sq(x, R, kind, eye, zero, one), k, m, COARSE_SCORE_GRID,
                                  "paraboloid" if kind == SUPERPARABOLOID else "plain")

        def score(S):
            row, _, cols = nearest(q_lm, S, [] if config.select == "points" else [w_lm])
            p_to_s = jnp.sqrt(row)
            return _mean_over(p_to_s, w_lm) if config.select == "points" else _symmetric_from(p_to_s, cols[0], w_lm)

        # the samples of all starts at once, their distances one start at a time (sampled one
        # start after the other, the solver took 4.13 instead of 3.14 ms per cloud, measured
        # 2026-12-22 on one core, blocks of 16 clouds)
        Ss = jax.vmap(sample)(xs, Rs, jax.random.split(key, xs.shape[0]))
        return jax.lax.map(score, Ss)

    use = {name: name in config.subfits for name in SUBFITS}
    # coarse stage: every axis assignment, on few points; keep the best start of each kind
    R_ell = jnp.asarray(_PERMS, dtype)
    coarse = lambda variant: jax.vmap(  # noqa: E731
        lambda x0, R0: run(x0, R0, variant, m0, config.n_coarse_stages, 1))
    x_ell0 = jax.vmap(lambda R: _init(half, R, SUPERELLIPSOID, (1.0, 1.0)))(R_ell)
    x_ell, _ = coarse("plain")(x_ell0, R_ell)
    i_ell = jnp.argmin(coarse_score(x_ell, R_ell, SUPERELLIPSOID))
    Re = R_ell[i_ell]
    # fine stage: robust LM on more points; tapered and bent continue from the plain fit
    if config.similarity:
        # also from the best start's e2 dual; the lower mean squared residual wins (untrimmed:
        # a trimmed one preferred a wrong shape that fits 70% of a clean cloud, measured)
        x2, R2 = jax.tree.map(lambda u, v: jnp.stack([u, v]), (x_ell[i_ell], Re), _e2_dual(x_ell[i_ell], Re))
        xes, ces = jax.vmap(lambda x0, R0: run(x0, R0, "plain", m, config.n_stages, 0, keep=1.0))(
            x2, R2)
        j = jnp.argmin(ces)
        xe, Re = xes[j], R2[j]
        # the bent sub-fit starts from the usual plain fit: from the chosen one, bent shapes
        # were recovered less often (clean 1.00 -> 0.94, measured); the tapered one from the
        # chosen one (from the usual one, plain partial views lost 0.94 -> 0.90)
        xf, Rf = xes[0], R2[0]
    else:
        xe, _ = run(x_ell[i_ell], Re, "plain", m, config.n_stages, 0)
        xf, Rf = xe, Re
    rs = config.n_refine_stages
    # deformations act along the local z axis: bending starts from the plain fit turned so
    # that its longest axis is z
    xl, Rl = _longest_axis_on_z(xf, Rf)
    xt = xb = xe
    Rt = Rb = Re
    if use["tapered"]:
        # tapering runs along z: try each axis of the plain fit as the tapering axis
        # (one stage from each, then the best one continues)
        x_ax, R_ax = xe[None], Re[None]  # the fits whose axes are tried
        if config.multistart:
            x_ax, R_ax = (xes, R2) if config.similarity else (x_ax, R_ax)
            x_ax, R_ax = jnp.concatenate([x_ax, x_ell]), jnp.concatenate([R_ax, R_ell])
        xs0, Rs0 = jax.vmap(lambda x, R: jax.vmap(lambda k: _axis_on_z(x, R, k))(jnp.arange(3)))(x_ax, R_ax)
        xs0, Rs0 = xs0.reshape(-1, _NPAR), Rs0.reshape(-1, 3, 3)
        if config.multistart:
            # and boxes in the eigenframe of a quadric fitted to the points, which follows a
            # partial view's shape more closely than its PCA frame (:func:`box_starts`), and
            # their coarse plain fits, each with its own axis on z (the plain fits' other axes
            # and a longer screening of the starts gained nothing, measured)
            Rq, tq, laq = box_starts(q_lm, w_lm)
            x_box0 = _start_vectors(tq, laq)
            x_box, _ = coarse("plain")(x_box0, Rq)
            xz, Rz = jax.vmap(lambda x, R: _axis_on_z(x, R, 2))(x_box, Rq)
            xs0, Rs0 = jnp.concatenate([xs0, xz, x_box0]), jnp.concatenate([Rs0, Rz, Rq])
        xts, cts = jax.vmap(lambda x0, R0: run(x0, R0, "tapered", m, 1, 0))(xs0, Rs0)
        it = jnp.argmin(cts)
        xt, Rt = xts[it], Rs0[it]
        if rs > 1:
            xt, _ = run(xt, Rt, "tapered", m, rs - 1, 0)
    extras = []  # (x (k, 14), R (k, 3, 3)) of the candidates, in the order of _candidates
    if use["bent"]:
        xb0, Rb = _bend_init(xl, Rl, q_lm, w_lm)
        if config.multistart:  # four starts; the lowest trimmed residual cost wins
            xbs0, Rbs = _bend_starts(xb0, Rb)
            xbs, cbs = jax.vmap(lambda x0, R0: run(x0, R0, "bent", m, rs, 0))(xbs0, Rbs)
            ib = jnp.argmin(cbs)
            xb, Rb = xbs[ib], Rbs[ib]
        else:
            xb, _ = run(xb0, Rb, "bent", m, rs, 0)
    xp, Rp = xe, Re
    if use["paraboloid"]:
        # one start per axis, opening towards the side where the cloud is wider (the rim)
        R_par = jax.vmap(lambda R, k: jnp.where(_rim_side(q_lm, w_lm, k) > 0, R, R @ jnp.asarray(_FLIP, dtype)))(
            R_ell, jnp.array([0, 1, 2]))
        x_par0 = jax.vmap(lambda R: _init(half, R, SUPERPARABOLOID, (1.0, 1.0)))(R_par)
        if config.multistart:
            # and along each axis of a quadric fitted to the points, either way
            Rpq, tpq, lapq = paraboloid_starts(q_lm, w_lm)
            R_par, x_par0 = jnp.concatenate([R_par, Rpq]), jnp.concatenate([x_par0, _start_vectors(tpq, lapq)])
        x_par, _ = coarse("paraboloid")(x_par0, R_par)
        cs = coarse_score(x_par, R_par, SUPERPARABOLOID)
        if config.multistart:
            # the fine stage from the best PCA start, from the best quadric start and from the e2
            # dual (the cross-section's other basin) of the better of them; the final scores
            # choose (choosing by the residual lost noisy and outlier-ridden bowls, measured)
            i_pca, i_q = jnp.argmin(cs[:3]), 3 + jnp.argmin(cs[3:])
            i_par = jnp.where(cs[i_pca] <= cs[i_q], i_pca, i_q)
            xd, Rd = _e2_dual(x_par[i_par], R_par[i_par])
            xp3, Rp3 = jnp.stack([x_par[i_pca], x_par[i_q], xd]), jnp.stack([R_par[i_pca], R_par[i_q], Rd])
            xps = jax.vmap(lambda x0, R0: _truncate_rim(run(x0, R0, "paraboloid", m, config.n_stages, 0)[0], R0,
                                                        qT_lm, w_lm))(xp3, Rp3)
            xp, Rp = xps[0], Rp3[0]
            extras.append((xps[1:], Rp3[1:]))
        else:  # (not a vmap of one: the defaults' fits stay bitwise what they were)
            i_par = jnp.argmin(cs)
            Rp = R_par[i_par]
            xp, _ = run(x_par[i_par], Rp, "paraboloid", m, config.n_stages, 0)
            xp = _truncate_rim(xp, Rp, qT_lm, w_lm)

    xs = jnp.concatenate([jnp.stack([xe, xt, xb, xp])] + [x for x, _ in extras])
    Rs = jnp.concatenate([jnp.stack([Re, Rt, Rb, Rp])] + [R for _, R in extras])
    variants = _slot_variants(config, all_draws=False)
    kinds = jnp.array([SUPERPARABOLOID if v == "paraboloid" else SUPERELLIPSOID for v in variants], jnp.int32)
    sqs = jax.vmap(lambda x, R, k: _to_sq(x, R, k, V, mu, L))(xs, Rs, kinds)
    keys = jax.random.split(key, 4)
    if len(variants) > 4:  # the candidates' keys leave the four sub-fits' keys as they were
        keys = jnp.concatenate([keys, jax.random.split(jax.random.fold_in(key, 4), len(variants) - 4)])
    return _Solved(sqs, keys)


#: Salt of the draws' keys (:func:`_solve_draws`): ``fold_in(key, DRAW_SALT + d)`` for draw
#: ``d >= 1``, apart from the other keys derived from a cloud's (0-4 and :func:`_aside_key`'s 1).
DRAW_SALT = 1000


def _solve_draws(points: jax.Array, inl: jax.Array, key: jax.Array, config: FitConfig) -> _Solved:
    """Phase 2 of :func:`fit_points` with ``config.draws``: :func:`_solve` as it is (one draw),
    or once per draw, one draw after another (``lax.map``): the first on the points as they are
    with ``key``, draw ``d >= 1`` on a random order of them (the LM and coarse stages use the
    first valid rows: another subset) with ``fold_in(key, DRAW_SALT + d)``. The slots of all
    draws, draw after draw.

    Not ``vmap``-ed over draws: that program hung ``ANY_VIEW``'s refit of tapered partial views
    three times in three tries when two blocks ran at once (both worker threads waiting on
    their results at 0% CPU; one worker, or ``lax.map``, finished; 2026-12-25, not understood:
    an XLA CPU runtime matter, the same program otherwise)."""
    if config.draws == 1:
        return _solve(points, inl, key, config)
    n = points.shape[0]
    keys = [key] + [jax.random.fold_in(key, DRAW_SALT + d) for d in range(1, config.draws)]
    perms = jnp.stack([jnp.arange(n)] + [jax.random.permutation(k, n) for k in keys[1:]])
    out = jax.lax.map(lambda a: _solve(points[a[0]], inl[a[0]], a[1], config), (perms, jnp.stack(keys)))
    return jax.tree.map(lambda v: v.reshape((-1,) + v.shape[2:]), out)


def _select(mask: jax.Array, sqs: Superquadric, scores: jax.Array, inlier_scores: jax.Array,
            config: FitConfig) -> FitResult:
    """Phase 4 of :func:`fit_points`: choose the sub-fit from the scores of phase 3 (:func:`_score`)."""
    slot_of = _slot_subfits(config)
    if len(slot_of) > 4:  # candidates and draws: the best of a sub-fit's slots is that sub-fit
        slots = [np.array([i for i, s in enumerate(slot_of) if s == j]) for j in range(4)]
        pick = jnp.stack([jnp.asarray(i)[jnp.argmin(inlier_scores[i])] for i in slots])
        sqs, scores, inlier_scores = jax.tree.map(lambda v: v[pick], sqs), scores[pick], inlier_scores[pick]
    use = {name: name in config.subfits for name in SUBFITS}
    # choose by the score on the filtered points (robust to isolated outliers), report the paper's
    allowed = jnp.array([use[name] for name in SUBFITS])
    cand = jnp.where(allowed, inlier_scores, jnp.inf)
    scores = jnp.where(allowed, scores, jnp.inf)
    if config.select == "points":
        # D(P,S) to the sample planes has no sampling floor, so near-ties are real: a closed
        # superellipsoid through a noisy bowl's points fits them as well as the open
        # superparaboloid. The one with far less surface away from the points (D(P,S) + D(S,P)
        # lower by SURFACE_MARGIN) wins; the simplest one lost noisy paraboloids (0.80 -> 0.70)
        lowest = jnp.argmin(cand)
        near = cand <= (1.0 + POINTS_WITHIN) * cand[lowest]
        least = jnp.argmin(jnp.where(near, scores, jnp.inf))
        best = jnp.where(scores[least] < (1.0 - SURFACE_MARGIN) * scores[lowest], least, lowest)
    else:
        # the sub-fits within SIMPLER_WITHIN of the best: smaller differences are sampling noise
        # of the score, not a better shape; the simplest of them (order of SUBFITS) is chosen
        best = jnp.argmax(cand <= (1.0 + SIMPLER_WITHIN) * jnp.min(cand))
    sq = jax.tree.map(lambda v: v[best], sqs)
    return FitResult(sq, scores[best], sqs, scores, best, jnp.sum(mask > 0).astype(jnp.int32))


class _Samples(NamedTuple):
    """The surface samples behind the scores of phase 3, one per result slot (internal)."""

    points: jax.Array  # (4, n_points, 3) cloud frame
    normals: jax.Array | None  # (4, n_points, 3) outward unit normals (select="points" only)
    spacing: jax.Array | None  # (4,) sqrt(area / n_points): the side of one sample's share (m; same)


def _samples(solved: _Solved, config: FitConfig) -> _Samples:
    """Phase 3a of :func:`fit_points`: a surface sample of ``config.n_points`` points of each
    sub-fit, each sampled as what it is (no deformation a sub-fit does not have). Cheap and
    elementwise, so it is ``vmap``-ed over a block of clouds (2.5x faster than one cloud at a
    time, measured)."""
    n, pts, nrm, spacing = config.n_points, [], [], []
    for j, variant in enumerate(_slot_variants(config)):
        sq = jax.tree.map(lambda v, j=j: v[j], solved.sqs)
        if config.select == "points":
            S, N, area = _sample_points_normals(sq, solved.keys[j], n, SCORE_GRID, variant)
            nrm.append(N)
            spacing.append(jnp.sqrt(area / n))
        else:
            S = _sample_points(sq, solved.keys[j], n, SCORE_GRID, variant)
        pts.append(S)
    if config.select == "points":
        return _Samples(jnp.stack(pts), jnp.stack(nrm), jnp.stack(spacing))
    return _Samples(jnp.stack(pts), None, None)


def _score(points: jax.Array, mask: jax.Array, inl: jax.Array, samples: _Samples,
           config: FitConfig) -> tuple[jax.Array, jax.Array]:
    """Phase 3b of :func:`fit_points`: the paper's ``D(P,S) + D(S,P)`` of each sub-fit, with
    ``S`` its sample of phase 3a (as large as the cloud's size limit), on all valid points and
    on the inliers: ``(S,)`` each (the solver's slots). One sub-fit after the other (an ``(N, N)`` distance matrix
    each; batched, such tensors are several times slower on CPU)."""
    mask = mask.astype(points.dtype)
    points_select = config.select == "points"
    cap = _truncation(points, inl) if points_select else None
    out = [_scores(points, mask, inl, samples.points[j], config.select,
                   samples.normals[j] if points_select else None, samples.spacing[j] if points_select else None,
                   cap) for j in range(samples.points.shape[0])]
    return jnp.stack([o[0] for o in out]), jnp.stack([o[1] for o in out])


#: A robust standard deviation of distances is this times their median (of a half-normal).
MEDIAN_TO_SD = 1.4826


def _set_aside(points: jax.Array, mask: jax.Array, inl: jax.Array, sq: Superquadric, key: jax.Array,
               config: FitConfig) -> tuple[jax.Array, jax.Array]:
    """Phase 5 of :func:`fit_points`, for ``config.refit_beyond > 0``: which points ``(N,)`` (1 or
    0) stay for the second pass, and ``()`` whether an inlier of ``inl`` is set aside.

    A point is set aside if its distance to the fit ``sq``'s surface (to the tangent plane of its
    nearest of ``config.n_points`` samples drawn with ``key``, :func:`point_distances`) exceeds
    both ``refit_beyond`` robust standard deviations of the inliers' distances
    (:data:`MEDIAN_TO_SD` times their median) and one sample spacing ``sqrt(area / n)`` (points of
    a clean cloud near sharp edges lie that far from their nearest sample's plane)."""
    d, spacing = point_distances(sq, points, mask.astype(points.dtype), key, config.n_points)
    far = d > jnp.maximum(config.refit_beyond * MEDIAN_TO_SD * weighted_median(d, inl), spacing)
    return (~far).astype(points.dtype), jnp.any(far & (inl > 0))


def _aside_key(key: jax.Array) -> jax.Array:
    """The key of :func:`_set_aside`'s surface sample, from a cloud's key."""
    return jax.random.fold_in(key, 1)


def _fit_inliers(points: jax.Array, mask: jax.Array, inl: jax.Array, key: jax.Array, config: FitConfig) -> FitResult:
    """Phases 2-4 of :func:`fit_points` on the inliers ``inl`` ``(N,)``."""
    solved = _solve_draws(points, inl, key, config)
    scores, inlier_scores = _score(points, mask, inl, _samples(solved, config), config)
    return _select(mask, solved.sqs, scores, inlier_scores, config)


def fit_points(points: jax.Array, mask: jax.Array, key: jax.Array, config: FitConfig = FitConfig()) -> FitResult:
    """Fit one SQ to one padded cloud (pure, jit/vmap friendly).

    Args:
      points: ``(N, 3)`` float, metres, cloud frame; rows with ``mask == 0`` are padding.
        Points should be in random order: the LM uses the first ``config.n_lm_points``
        valid rows (:func:`prepare_clouds` shuffles).
      mask: ``(N,)`` 1 for valid points; at least ~20 valid points.
      key: PRNG key (surface sampling for the scores).
      config: static :class:`FitConfig`.
    Returns:
      :class:`FitResult` in the cloud frame.
    """
    config.check()
    inl = _inliers(points, mask, config)
    res = _fit_inliers(points, mask, inl, key, config)
    if config.refit_beyond:  # with none set aside, inl * keep is inl: the same fit again
        keep, _ = _set_aside(points, mask, inl, res.sq, _aside_key(key), config)
        res = _fit_inliers(points, mask, inl * keep, key, config)
    return res


# ----------------------------------------------------------------------------- host wrappers


def prepare_clouds(clouds: Sequence[np.ndarray], n_points: int = 1000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Downsample (random subset) and shuffle clouds, pad them to ``(B, n_points, 3)``.

    Returns ``(points (B, n, 3) float64, mask (B, n) float64)``; padded rows repeat
    the cloud's first point and have mask 0.
    """
    rng = np.random.default_rng(seed)
    B = len(clouds)
    P = np.zeros((B, n_points, 3))
    M = np.zeros((B, n_points))
    for b, c in enumerate(clouds):
        c = np.asarray(c, np.float64)
        if c.ndim != 2 or c.shape[1] != 3 or len(c) == 0:
            raise ValueError(f"cloud {b}: expected a non-empty (N, 3) array, got shape {c.shape}")
        idx = rng.permutation(len(c))[:n_points]
        k = len(idx)
        P[b, :k] = c[idx]
        P[b, k:] = c[idx[0]]
        M[b, :k] = 1.0
    return P, M


@partial(jax.jit, static_argnames=("config",))
def _fit_batch_program(points: jax.Array, mask: jax.Array, keys: jax.Array, keep: jax.Array,
                       config: FitConfig) -> FitResult:
    """Fit ``(B, N, 3)`` padded clouds (``keys`` ``(B,)``) in one compiled call: the same
    computation as :func:`fit_points` on each cloud, in one pass (with ``config.refit_beyond``,
    the host calls it again for the clouds with points :func:`_set_aside` sets aside, ``keep``
    ``(B, N)`` the points that stay; unused otherwise).

    The LM solver (phase 2, at most ``n_lm_points`` points per cloud) is ``vmap``-ed over
    the clouds: its many small operations then run once for the whole block (measured on
    2 cores: the solver 2.5x and the whole fit 1.5x faster per cloud in blocks of 16 than
    one cloud at a time), and so are the scores' surface samples. The phases with an
    ``(N, N)`` distance matrix (outlier filter, scores) go one cloud at a time
    (``lax.map``): batched, those tensors are several times slower on CPU.
    """
    inl = jax.lax.map(lambda a: _inliers(a[0], a[1], config), (points, mask))
    if config.refit_beyond:
        inl = inl * keep
    solved = jax.vmap(lambda p, w, k: _solve_draws(p, w, k, config))(points, inl, keys)
    samples = jax.vmap(lambda s: _samples(s, config))(solved)
    scores, inlier_scores = jax.lax.map(lambda a: _score(*a, config), (points, mask, inl, samples))
    return jax.vmap(lambda w, s, sc, isc: _select(w, s, sc, isc, config))(mask, solved.sqs, scores, inlier_scores)


#: :func:`_fit_batch_program`, loaded from disk in a fresh process while the compile cache is on
#: (:mod:`._aot`: its trace and lowering take about 8 s). Call with ``config=`` as a keyword.
_fit_batch = exported(_fit_batch_program, static_argnames=("config",))


@partial(jax.jit, static_argnames=("config",))
def _set_aside_batch(points: jax.Array, mask: jax.Array, keys: jax.Array, sqs: Superquadric,
                     config: FitConfig) -> tuple[jax.Array, jax.Array]:
    """:func:`_set_aside` of each of ``(B, N, 3)`` padded clouds and their fits ``sqs`` ``(B,)``:
    ``keep`` ``(B, N)`` and ``(B,)`` whether any inlier is set aside."""
    def one(a):
        p, w, k, sq = a
        return _set_aside(p, w, _inliers(p, w, config), sq, _aside_key(k), config)

    return jax.lax.map(one, (points, mask, keys, sqs))


def _workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


#: Block sizes (clouds per compiled call): three fixed ones, so any batch size reuses one of
#: at most three compilations, and one batch uses one of them (a second program compiled in a
#: fresh process costs 40-60 s, trace included, without the compile cache: filling the tail
#: of a batch of 200 with blocks of 4 made ``ptool demo`` on an empty cache take 141-154 s
#: instead of 88, 2026-12-18). The solver is vmapped over a block, which pays: per cloud on
#: one core, blocks of 16 were 1.26x faster than blocks of 4 (2026-12-18), and blocks of 16 /
#: 20 / 25 took 5.76 / 5.61 / 5.51 ms (2026-12-22, 400 clouds, interleaved, minima of 5).
#: There is no block of 1: a lone cloud in a block of 4 took 114 ms against 70 ms alone.
BLOCK_SIZES = (4, 16, 25)


def _block_size(n_clouds: int, workers: int) -> int:
    """Clouds per compiled call for a batch of ``n_clouds`` on ``workers`` cores (:data:`BLOCK_SIZES`).

    The smallest block only when no other is as small as a core's share (per cloud it is the
    slowest); otherwise, among those that are, the one that leaves the busiest core the
    fewest cloud slots, padding included, and the larger on a tie.
    So the projection's batches (multiples of 50 clouds) split evenly into blocks of 25:
    200 clouds on 2 cores are 4 + 4 blocks of 25, where blocks of 16 were 7 + 6 and one core
    worked a block longer (2026-12-22, 21 calls of each interleaved in one process: 1.10x
    faster in the paired median, 14 of 20 pairs faster; median 266 -> 286 fits/s, best 285
    -> 314)."""
    per_worker = -(-n_clouds // workers)
    fitting = [b for b in BLOCK_SIZES[1:] if b <= per_worker] or [BLOCK_SIZES[0]]

    def slots(b: int) -> int:
        return -(-(-(-n_clouds // b)) // workers) * b

    return min(fitting, key=lambda b: (slots(b), -b))


#: Clouds whose keys one call of :func:`_cloud_keys` derives (a fixed shape: one compilation).
KEY_CHUNK = 256


@jax.jit
def _cloud_keys(key: jax.Array, start: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Key data ``(KEY_CHUNK, ...)`` of ``fold_in(key, start + j)`` and each such key's
    downsampling seed ``(KEY_CHUNK,)`` int32, for ``j < KEY_CHUNK``."""
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(start + jnp.arange(KEY_CHUNK))
    seeds = jax.vmap(lambda k: jax.random.randint(k, (), 0, 2**31 - 1))(keys)
    return jax.random.key_data(keys), seeds


def fit_superquadrics(
    clouds: Sequence[np.ndarray],
    key: jax.Array | int = 0,
    config: "FitConfig | Fallback" = FitConfig(),
    *,
    workers: int | None = None,
    progress: bool = False,
    min_points: int = 20,
    return_refitted: bool = False,
) -> "FitResult | tuple[FitResult, np.ndarray]":
    """Fit one SQ to each of many clouds (a list of ``(N_i, 3)`` arrays, metres).

    Clouds are validated, downsampled to ``config.n_points`` (random subset), padded
    with a mask and fitted in blocks by one jit-compiled computation per block size
    (:data:`BLOCK_SIZES`; the last block is padded), ``workers`` blocks at a time on
    separate cores (default: all). Cloud ``i`` gets the key ``fold_in(key, i)``, so
    results do not depend on the batch layout or the number of cores, up to rounding
    (a vmapped block orders the solver's float32 arithmetic differently: ~0.1% of the
    score). The solver runs in ``config.dtype``; results are float64. ``config`` may be a
    :class:`Fallback` (e.g. :data:`ANY_VIEW`): a first fit of every cloud, then a second one,
    with another configuration, of the clouds the first fitted badly. With
    ``FitConfig.refit_beyond`` the clouds in which points far from their fit are set aside are
    fitted again without them (:func:`_set_aside`).

    Returns:
      A batched :class:`FitResult` (leading axis = clouds, in input order); with
      ``return_refitted``, also a ``(B,)`` bool array: which clouds a :class:`Fallback`
      refitted with its ``then`` (all False for a :class:`FitConfig`).
    Raises:
      CloudError: a cloud is empty, too small, non-finite or degenerate.
    """
    from ._io import validate_points

    if len(clouds) == 0:
        raise ValueError("fit_superquadrics: no clouds given")
    config.check()
    clouds = [validate_points(np.asarray(c), min_points=min_points, path=f"cloud {i}") for i, c in enumerate(clouds)]
    if isinstance(key, int):
        key = jax.random.key(key)
    if not jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.wrap_key_data(key)  # a legacy uint32 key: the same stream, typed
    B = len(clouds)
    workers = workers or _workers()
    # keys and downsampling seeds per cloud (and per padding slot), from fold_in(key, i):
    # independent of the batch layout. Host-side work is NumPy and fixed-shape programs, so a
    # new batch size compiles nothing but, at most, a new block size's fit program.
    block = _block_size(B, workers)
    n_keys = -(-B // block) * block
    kd, seeds = zip(*(jax.tree.map(np.asarray, _cloud_keys(key, s)) for s in range(0, n_keys, KEY_CHUNK)))
    kd, seeds = np.concatenate(kd), np.concatenate(seeds)
    impl = jax.random.key_impl(key)
    refitted = np.zeros(B, bool)
    if not isinstance(config, Fallback):
        out = _fit_keyed(clouds, kd, seeds, impl, config, workers, progress)
    else:
        out = _fit_keyed(clouds, kd, seeds, impl, config.first, workers, progress)
        refitted = np.asarray(config.to_refit(out), bool)
        redo = np.flatnonzero(refitted)
        if len(redo):
            again = _fit_keyed([clouds[i] for i in redo], kd[redo], seeds[redo], impl, config.then, workers, progress)
            out = jax.tree.map(lambda a, b: _replace_rows(a, redo, b), out, again)
    # concatenated in NumPy and device_put: jnp operations (jnp.asarray included) compile anew
    # for every batch size, 1.5-2 s in all (measured)
    out = jax.tree.map(jax.device_put, out)
    return (out, refitted) if return_refitted else out


def _replace_rows(a: np.ndarray, rows: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a`` with ``a[rows] = b`` (a copy; dtypes of ``a``)."""
    a = np.array(a)
    a[rows] = b
    return a


def _fit_keyed(clouds: list[np.ndarray], kd: np.ndarray, seeds: np.ndarray, impl, config: FitConfig,
               workers: int, progress: bool, keep: np.ndarray | None = None, block: int | None = None) -> FitResult:
    """:func:`fit_superquadrics` on validated ``clouds`` with the key data ``kd`` and
    downsampling ``seeds`` of each cloud (rows beyond ``len(clouds)``: the padding slots'; if
    there are too few, row 0 pads). Returns a NumPy :class:`FitResult` of ``len(clouds)`` rows
    (floats as float64).

    With ``config.refit_beyond``, the clouds in which :func:`_set_aside` sets an inlier aside are
    fitted again, in blocks of the first pass's size, by a call with ``keep``: ``(B, n_points)``
    the points of each downsampled cloud that stay (the same seeds downsample the same way)."""
    from ._progress import progress_bar

    B = len(clouds)
    block = block or _block_size(B, workers)
    n_blocks = -(-B // block)
    n = n_blocks * block
    if len(kd) < n:
        kd = np.concatenate([kd, np.repeat(kd[:1], n - len(kd), axis=0)])
        seeds = np.concatenate([seeds, np.repeat(seeds[:1], n - len(seeds))])
    pad = n - B
    PM = [prepare_clouds([c], config.n_points, int(sd)) for c, sd in zip(clouds, seeds)]
    P = np.concatenate([p for p, _ in PM] + [PM[0][0]] * pad)
    M = np.concatenate([m for _, m in PM] + [PM[0][1]] * pad)
    dt = np.dtype(config.dtype)
    K = np.ones(M.shape, dt) if keep is None else np.concatenate([keep, np.ones((pad, M.shape[1]))]).astype(dt)
    first_pass = bool(config.refit_beyond) and keep is None

    def run(i):
        sl = slice(i * block, (i + 1) * block)
        keys = jax.random.wrap_key_data(kd[sl], impl=impl)
        p, m = P[sl].astype(dt), M[sl].astype(dt)
        out = _fit_batch(p, m, keys, K[sl], config=config)
        aside = _set_aside_batch(p, m, keys, out.sq, config=config) if first_pass else ()
        return jax.tree.map(np.asarray, (out, aside))

    with ThreadPoolExecutor(workers) as ex:
        bar = progress_bar(ex.map(run, range(n_blocks)), total=B, enabled=progress,
                           desc="fitting" if keep is None else "refitting", unit="cloud", step=block)
        outs, asides = zip(*bar)
    out = jax.tree.map(lambda *v: np.concatenate(v)[:B].astype(
        np.float64 if np.issubdtype(v[0].dtype, np.floating) else v[0].dtype), *outs)
    if first_pass:
        kept, any_aside = (np.concatenate(v)[:B] for v in zip(*asides))
        redo = np.flatnonzero(any_aside)
        if len(redo):
            again = _fit_keyed([clouds[i] for i in redo], kd[redo], seeds[redo], impl, config, workers, progress,
                               keep=kept[redo], block=block)
            out = jax.tree.map(lambda a, b: _replace_rows(a, redo, b), out, again)
    return out


def fit_superquadric(points: np.ndarray, key: jax.Array | int = 0, config: "FitConfig | Fallback" = FitConfig()
                     ) -> FitResult:
    """Fit one SQ to one cloud ``points`` ``(N, 3)`` (metres). See :func:`fit_superquadrics`.

    >>> import numpy as np, ptool_jax as pt
    >>> sq = pt.Superquadric.create(scale=[0.02, 0.02, 0.1], shape=[0.3, 1.0])
    >>> cloud = pt.sample_surface(sq, pt.random_key(0), 1000).points
    >>> fit = pt.fit_superquadric(np.asarray(cloud))
    >>> bool(fit.fit_score < 0.005), pt.SUBFITS[int(fit.subfit)] in pt.SUBFITS
    (True, True)
    """
    res = fit_superquadrics([points], key, config)
    return jax.tree.map(lambda v: v[0], res)
