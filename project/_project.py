"""Projection: assess a tool's point cloud for a task (METHOD.md 8-9).

``project(cloud, task, mass)`` plants seeds, fits an SQ to every seeded cloud in one
batched call, builds every candidate p-tool (ordered pairs with the action part's
alternative orientations, plus single-part p-tools), scores them all with the task
function in one batched call and picks the best by a normalised weighted vote of fit
and task scores. ``mode="gradient"`` then refines the best candidates by gradient
ascent on the same vote. ``project_tasks`` shares the seeding and fitting between tasks.
"""

from __future__ import annotations

import time
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

import ptool_jax as pt
from ptool_jax._ptool import _ptool_arrays

from ._candidates import CandidateSet, build_candidates
from ._defaults import CAVITY_TASKS, DEFAULT_WEIGHTS
from ._gradient import GradientConfig, refine
from ._seeding import SeedConfig, seed_regions
from ._task_functions import TASK_NAMES, TaskFunctionLike, resolve_task_function

__all__ = ["Alternative", "CandidateScores", "ProjectionResult", "project", "project_tasks", "score_candidates", "vote",
           "voted_on", "CAVITY_TASKS", "DEFAULT_WEIGHTS", "MODES", "MAX_WORK_POINTS"]

MODES = ("random", "gradient")
#: Clouds with more points are randomly subsampled to this many for seeding and scoring
#: (the fitter uses at most 1000 points per seeded cloud anyway).
MAX_WORK_POINTS = 4000


class Alternative(NamedTuple):
    """A runner-up candidate."""

    vector: np.ndarray  # (25,) p-tool
    score: float  # raw task output
    category: int  # 1..4
    fit_score: float  # m
    vote: float


class ProjectionResult(NamedTuple):
    """The assessment of one tool for one task. Lengths m, mass kg, cloud frame unless said."""

    task: str
    category: int  # 1 (no good) .. 4 (very good)
    score: float  # the task function's output for the best p-tool, on the scale score_scale
    vote: float  # its normalised weighted vote
    fit_score: float  # m, D(P, S_g u S_a) + D(S_g u S_a, P) on the cloud
    ptool: pt.PTool  # the best p-tool; .rotation / .translation place it on the cloud
    vector: np.ndarray  # (25,)
    grasp_sq: pt.Superquadric  # placed on the input cloud
    action_sq: pt.Superquadric
    single_part: bool  # one SQ used as grasp and action
    grasp_indices: np.ndarray  # indices of the input cloud's points on the grasp part
    action_indices: np.ndarray  # ... on the action part (== grasp_indices for a single part)
    pose: np.ndarray  # (4, 4) cloud frame -> task frame: the tool held as the task needs
    mass: float
    com: np.ndarray  # (3,) centre of mass, cloud frame
    inertia: np.ndarray  # (3, 3) kg m^2 about the centre of mass, cloud frame axes
    alternatives: list[Alternative]  # the next best candidates, best first
    mode: str
    n_candidates: int
    n_in_domain: int  # candidates inside the task function's training box (the ones voted on)
    seconds: dict[str, float]  # per stage; seed_and_fit and candidates are shared by the tasks of one
    # project_tasks call, total = all stages (so it counts the shared ones in full)
    score_scale: str = "raw"  # the task function's output: "raw" (task units) or "log1p" (log(1 + output))


def _check_inputs(cloud, mass, mode, weights, n_seeds, n_radii):
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    try:
        m = float(mass)
    except (TypeError, ValueError):
        raise ValueError(f"mass must be a positive number of kilograms, got {mass!r}") from None
    if not (np.isfinite(m) and m > 0):
        raise ValueError(f"mass must be a positive number of kilograms, got {mass!r}")
    w = tuple(float(x) for x in weights)
    if len(w) != 2 or min(w) < 0 or sum(w) <= 0:
        raise ValueError(f"weights are (fit, task), non-negative and not both 0; got {weights!r}")
    if int(n_seeds) < 1 or int(n_radii) < 1:
        raise ValueError(f"need n_seeds >= 1 and n_radii >= 1, got {n_seeds}, {n_radii}")
    normals = None
    if isinstance(cloud, pt.PointCloud):
        pts = pt.validate_points(cloud.points, path=cloud.path)
        if not cloud.normals_estimated:  # estimated normals point the wrong way inside a cavity
            normals = np.asarray(cloud.normals, np.float64)
            if normals.shape != pts.shape:
                raise ValueError(f"the cloud's normals have shape {normals.shape}, its points {pts.shape}")
    elif isinstance(cloud, (str, bytes)) or hasattr(cloud, "__fspath__"):
        loaded = pt.load_cloud(cloud, estimate_normals=False)  # the file's or faces' normals, else zero rows
        pts, normals = loaded.points, loaded.normals
    else:
        pts = pt.validate_points(cloud)
    if normals is not None and not np.any(normals):
        normals = None
    return pts, normals, m, w


_PREDICT_BLOCK = 4096


def _padded(fn, features: np.ndarray) -> np.ndarray:
    """``fn`` on ``(K, 31)`` features in blocks of :data:`_PREDICT_BLOCK` rows (the last one
    padded), so one compilation serves every cloud's candidate count (padding to a multiple
    of the block instead compiled once per multiple)."""
    K = len(features)
    out = []
    for s in range(0, K, _PREDICT_BLOCK):
        blk = features[s:s + _PREDICT_BLOCK]
        pad = _PREDICT_BLOCK - len(blk)
        if pad:
            blk = np.concatenate([blk, np.broadcast_to(blk[:1], (pad, features.shape[1]))])
        out.append(np.asarray(fn(jnp.asarray(blk)), np.float64)[:_PREDICT_BLOCK - pad])
    return np.concatenate(out) if out else np.zeros(0)


#: Candidates may lie this fraction of the training range outside the task function's
#: training inputs (per kept dimension) before they are left out of the vote.
DOMAIN_MARGIN = 0.05
#: ... and must have at least this kernel correlation with some training input (the
#: task function's ``support``; 0.3 = within ~1.55 lengthscales of a training p-tool).
MIN_SUPPORT = 0.3


def _domain(tf: TaskFunctionLike, features: np.ndarray) -> np.ndarray:
    """``(K,)`` bool: candidates the task function has evidence for: inside its training box
    and near a training input (all True when the task function does not say). A GP's mean
    is unreliable away from its data, and an argmax over candidates would pick exactly the
    extrapolated ones."""
    ok = np.ones(len(features), bool)
    if hasattr(tf, "input_bounds"):
        lo, hi = (np.asarray(b, float) for b in tf.input_bounds())
        pad = DOMAIN_MARGIN * (hi - lo)
        F = features[:, np.asarray(tf.kept)]
        ok &= np.all((F >= lo - pad) & (F <= hi + pad), axis=1)
    if hasattr(tf, "support"):
        ok &= _padded(tf.support, features) >= MIN_SUPPORT
    return ok


def _task_scores(name: str, tf: TaskFunctionLike, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(raw (K,), in_domain (K,) bool)``: the task function's outputs for candidate
    ``features (K, 31)``, clipped to its output bounds, and which candidates it has
    evidence for (:func:`_domain`)."""
    raw = _padded(tf.predict, features)
    if raw.shape != (len(features),) or not np.all(np.isfinite(raw)):
        raise RuntimeError(f"task function {name!r} returned shape {raw.shape} / non-finite values for "
                           f"{len(features)} candidates")
    if hasattr(tf, "output_bounds"):
        raw = np.clip(raw, *tf.output_bounds())  # no more than the training data showed
    return raw, _domain(tf, features)


def _voted_on(in_domain: np.ndarray) -> np.ndarray:
    """``(K,)`` bool: the candidates the vote is over, the in-domain ones, or all of them
    when none is (the vote then ranks extrapolations; ``n_in_domain`` reports 0)."""
    return in_domain if in_domain.any() else np.ones_like(in_domain)


def vote(fit: np.ndarray, raw: np.ndarray, weights: tuple[float, float] = DEFAULT_WEIGHTS) -> np.ndarray:
    """The normalised weighted vote ``(K,)`` of candidates with fit scores ``fit (K,)`` (m,
    lower is better) and task outputs ``raw (K,)``: ``w_fit * (1 - fit_n) + w_task * task_n``,
    both normalised to [0, 1] over the candidates. Projection picks its argmax among the
    in-domain candidates (:func:`score_candidates` gives both inputs)."""
    f = (fit - fit.min()) / max(np.ptp(fit), 1e-12)
    t = (raw - raw.min()) / max(np.ptp(raw), 1e-12)
    return weights[0] * (1.0 - f) + weights[1] * t


def _regions_on_cloud(points: np.ndarray, grasp: pt.Superquadric, action: pt.Superquadric, single: bool,
                      key: jax.Array) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the cloud points nearest to each part (points far from both are left out)."""
    from scipy.spatial import cKDTree

    kg, ka = jax.random.split(key)
    Sg = np.asarray(pt.sample_surface(grasp, kg, 512).points)
    Sa = np.asarray(pt.sample_surface(action, ka, 512).points)
    # a k-d tree of the 512 samples: 0.4 s per task on a 5.5k-point scan by broadcasting
    # (N, 512, 3) differences, a few ms this way (the same exact distances)
    dg, da = cKDTree(Sg).query(points)[0], cKDTree(Sa).query(points)[0]
    d = np.minimum(dg, da)
    near = d <= max(3.0 * np.median(d), 0.005)
    if single:
        idx = np.flatnonzero(near)
        return idx, idx
    return np.flatnonzero(near & (dg <= da)), np.flatnonzero(near & (da < dg))


@jax.jit
def _winner(grasp: pt.Superquadric, action: pt.Superquadric, mass: jax.Array):
    """The winning p-tool, its 25-number vector and its mass properties (canonical frame), in
    one compiled call (op by op they took ~0.15 s per task)."""
    ptool = pt.PTool.from_superquadrics(grasp, action, mass)
    return ptool, ptool.to_vector(), ptool.mass_properties()


def task_seconds(seconds: dict[str, float]) -> float:
    """A task's own stages of one projection's ``seconds`` (the shared seeding, fitting and
    candidates apart; result files written before the ``result`` stage was timed lack it)."""
    return seconds["task_function"] + seconds["refine"] + seconds.get("result", 0.0)


def _task_pose(vector: np.ndarray, rotation: np.ndarray, translation: np.ndarray, task: str) -> np.ndarray:
    """``(4, 4)`` cloud -> task frame (grasp centre at the origin, action part as the task needs)."""
    from sims_mjx import task_rotation

    Rt = np.asarray(task_rotation(vector, task))
    R = Rt @ np.asarray(rotation).T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ np.asarray(translation)
    return T


class _Shared(NamedTuple):
    """Seeding and fitting, shared by all tasks of one cloud."""

    points: np.ndarray  # the input cloud
    work: np.ndarray  # the subsampled working cloud
    candidates: CandidateSet
    caps: np.ndarray  # (M,) bool, seeded fits that are the closed cap of a solid (ptool_jax.is_cap)
    seconds: dict[str, float]


def _prepare(points: np.ndarray, normals: np.ndarray | None, mass: float, seeds: SeedConfig, key: jax.Array,
             fit_config: pt.FitConfig, max_pairs: int, progress: bool) -> _Shared:
    k_sub, k_seed, k_fit, k_cand = jax.random.split(key, 4)
    rng = np.random.default_rng(np.asarray(jax.random.randint(k_sub, (2,), 0, 2**31 - 1)))
    n = len(points)
    keep = np.arange(n) if n <= MAX_WORK_POINTS else rng.choice(n, MAX_WORK_POINTS, False)
    work = points[keep]
    if len(work) < seeds.min_points:
        raise pt.CloudError(f"the cloud has {len(work)} points; projection needs at least {seeds.min_points} "
                            "to plant seeds")
    t0 = time.perf_counter()
    regions, _, _ = seed_regions(work, np.random.default_rng(np.asarray(jax.random.randint(k_seed, (2,), 0, 2**31 - 1))),
                                 seeds)
    seeded = [work[r] for r in regions]
    fits = pt.fit_superquadrics(seeded, k_fit, fit_config, progress=progress)
    t1 = time.perf_counter()
    cands = build_candidates(work, regions, fits, mass, k_cand, max_pairs=max_pairs)
    if normals is None:  # which side the material is on is unknown: no fit is taken for a cap
        caps = np.zeros(len(regions), bool)
    else:
        wn = normals[keep]
        caps = pt.is_cap(fits.sq.kind, pt.cavity_fractions(fits.sq, seeded, [wn[r] for r in regions]))
    t2 = time.perf_counter()
    return _Shared(points, work, cands, caps, {"seed_and_fit": t1 - t0, "candidates": t2 - t1})


def voted_on(task: str, in_domain: np.ndarray, action_cap: np.ndarray) -> np.ndarray:
    """``(K,)`` bool: the candidates a task's vote is over, from which are in the task
    function's domain and whose action part is the cap of a solid (both ``(K,)`` bool, as
    :func:`score_candidates` gives them): the in-domain ones (all, when none is), less, for a
    task of :data:`CAVITY_TASKS`, the caps (unless that leaves none)."""
    inside = _voted_on(np.asarray(in_domain, bool))
    if task in CAVITY_TASKS:
        holds = inside & ~np.asarray(action_cap, bool)
        if holds.any():
            return holds
    return inside


def _vote_mask(name: str, tf: TaskFunctionLike, shared: _Shared) -> tuple[np.ndarray, np.ndarray, int]:
    """``(raw (K,), voted on (K,) bool, n_in_domain)`` of one task: the task function's
    outputs, the candidates the vote is over (:func:`voted_on`) and how many are in its domain."""
    c = shared.candidates
    raw, inside = _task_scores(name, tf, c.features)
    # reported as is: 0 means the vote is over extrapolations
    return raw, voted_on(name, inside, shared.caps[c.action]), int(inside.sum())


def _assess(shared: _Shared, task: str | TaskFunctionLike, mass: float, weights: tuple[float, float], mode: str,
            key: jax.Array, top_k: int, gradient: GradientConfig) -> ProjectionResult:
    name, tf = resolve_task_function(task)
    c = shared.candidates
    t0 = time.perf_counter()
    raw, inside, n_in_domain = _vote_mask(name, tf, shared)
    votes = np.full(len(raw), -np.inf)
    votes[inside] = vote(c.fit[inside], raw[inside], weights)
    order = np.argsort(-votes, kind="stable")
    t1 = time.perf_counter()
    best = int(order[0])
    alts = c.alternatives
    g_sq = jax.tree.map(lambda v: v[c.grasp[best]], c.sqs)
    a_sq = jax.tree.map(lambda v: v[c.action[best], c.orientation[best]], alts)
    best_raw, best_fit, best_vote = float(raw[best]), float(c.fit[best]), float(votes[best])
    single = bool(c.grasp[best] == c.action[best])
    two = (c.grasp[order] != c.action[order]) & inside[order]
    k = order[two][: gradient.top_k]  # two-part candidates inside the training box
    if mode == "gradient" and len(k):
        G = jax.tree.map(lambda v: v[c.grasp[k]], c.sqs)
        A = jax.tree.map(lambda v: v[c.action[k], c.orientation[k]], alts)
        mask = np.ones(len(c.points))
        ref = refine(G, A, mass, tf.predict, c.points, mask, key, weights=weights,
                     task_range=(raw[inside].min(), raw[inside].max()),
                     fit_range=(c.fit[inside].min(), c.fit[inside].max()),
                     output_bounds=tf.output_bounds() if hasattr(tf, "output_bounds") else None, config=gradient)
        # the refined p-tools' features in one compiled call (op by op: ~0.25 s per task)
        ok = _domain(tf, np.asarray(_ptool_arrays(ref.grasp, ref.action, jnp.asarray(mass, jnp.float64))[1]))
        j = int(np.argmax(np.where(ok, ref.vote, -np.inf)))
        if ok[j] and ref.vote[j] > best_vote:
            g_sq = jax.tree.map(lambda v: v[j], ref.grasp)
            a_sq = jax.tree.map(lambda v: v[j], ref.action)
            best_raw, best_fit, best_vote = float(ref.raw[j]), float(ref.fit[j]), float(ref.vote[j])
            single = False
    t2 = time.perf_counter()
    # a single-part p-tool: the action part is the grasp part (its centre on the grasp's)
    ptool, vector, mp = _winner(g_sq, a_sq.replace(centre=g_sq.centre) if single else a_sq,
                                jnp.asarray(mass, jnp.float64))
    vector = np.asarray(vector)
    R, t = np.asarray(ptool.rotation), np.asarray(ptool.translation)
    gi, ai = _regions_on_cloud(shared.points, g_sq, a_sq, single, key)
    alternatives = [
        Alternative(c.vectors[i], float(raw[i]), int(tf.category(raw[i])), float(c.fit[i]), float(votes[i]))
        for i in order[1: top_k + 1] if np.isfinite(votes[i])
    ]
    seconds = dict(shared.seconds, task_function=t1 - t0, refine=t2 - t1, result=time.perf_counter() - t2, total=0.0)
    seconds["total"] = sum(seconds.values())
    return ProjectionResult(
        task=name, category=int(tf.category(best_raw)), score=best_raw, vote=best_vote, fit_score=best_fit,
        ptool=ptool, vector=vector, grasp_sq=g_sq, action_sq=a_sq, single_part=single, grasp_indices=gi,
        action_indices=ai, pose=_task_pose(vector, R, t, name) if name in TASK_NAMES else np.eye(4),
        mass=mass, com=R @ np.asarray(mp.com) + t, inertia=R @ np.asarray(mp.inertia) @ R.T,
        alternatives=alternatives, mode=mode, n_candidates=len(c.fit), n_in_domain=n_in_domain,
        seconds=seconds, score_scale=str(getattr(tf, "output", "raw")),
    )


def _setup(points, normals, tasks, mass, n_seeds, n_radii, seed, fit_config, max_pairs, progress,
           caps: bool = False):
    """Resolved task functions, the shared seeding and fitting, and the tasks' key (one
    derivation from ``seed`` for :func:`project_tasks` and :func:`score_candidates`). The
    seeded fits' caps are found when a task of :data:`CAVITY_TASKS` needs them, or ``caps``."""
    resolved = [resolve_task_function(t) for t in tasks]  # fail fast on a bad task name
    if not resolved:
        raise ValueError("no task given")
    if not (caps or any(name in CAVITY_TASKS for name, _ in resolved)):
        normals = None
    k_prep, k_task = jax.random.split(jax.random.key(int(seed)))
    shared = _prepare(points, normals, mass, SeedConfig(n_seeds=int(n_seeds), n_radii=int(n_radii)), k_prep,
                      fit_config, max_pairs, progress)
    return resolved, shared, k_task


def project_tasks(cloud, tasks: Sequence[str | TaskFunctionLike], mass: float, *, n_seeds: int = 20,
                  n_radii: int = 10, weights: tuple[float, float] = DEFAULT_WEIGHTS, mode: str = "random",
                  seed: int = 0, top_k: int = 5, max_pairs: int = 2000,
                  fit_config: pt.FitConfig = pt.FitConfig(), gradient: GradientConfig = GradientConfig(),
                  progress: bool = False) -> list[ProjectionResult]:
    """Assess one tool for several tasks, seeding and fitting it once. See :func:`project`."""
    points, normals, m, w = _check_inputs(cloud, mass, mode, weights, n_seeds, n_radii)
    resolved, shared, k_task = _setup(points, normals, tasks, m, n_seeds, n_radii, seed, fit_config, max_pairs,
                                      progress)
    return [_assess(shared, tf, m, w, mode, jax.random.fold_in(k_task, i), top_k, gradient)
            for i, (_, tf) in enumerate(resolved)]


def project(cloud, task: str | TaskFunctionLike, mass: float, n_seeds: int = 20, n_radii: int = 10,
            weights: tuple[float, float] = DEFAULT_WEIGHTS, mode: str = "random", seed: int = 0,
            **kwargs) -> ProjectionResult:
    """Assess a tool for a task from its point cloud and mass (METHOD.md 8).

    Args:
      cloud: ``(N, 3)`` points in metres (cloud frame), a :class:`ptool_jax.PointCloud`
        or a path to a cloud/mesh file. No segmentation needed. The normals of a
        PointCloud, or of a file (its own or its faces'), tell a bowl from the convex cap
        of a solid: a task of :data:`CAVITY_TASKS` (scooping) does not vote for a candidate
        whose action part is a cap (``ptool_jax.is_cap``). Bare points, and normals that
        were all estimated from the points (``PointCloud.normals_estimated``), do not say
        which side is out, so no candidate is taken for a cap.
      task: a task name (``hammering_nail``, ``lifting_pancake``, ``rolling_dough``,
        ``cutting_lasagna``, ``scooping_grains``: loads the shipped task function) or a
        task-function object (``predict``, ``category``).
      mass: the tool's mass in kg (> 0).
      n_seeds, n_radii: seeds and sphere radii per seed (20 x 10 = 200 seeded clouds).
      weights: ``(w_fit, w_task)`` of the vote (default :data:`DEFAULT_WEIGHTS`, (1, 0.25);
        the paper's is (1, 1)); ``(1, 0)`` is the "only fitting" ablation.
      mode: ``"random"`` (the paper) or ``"gradient"`` (refine the best candidates by
        gradient ascent on the vote, :mod:`project._gradient`).
      seed: all randomness derives from it: equal seeds give equal results.
      kwargs: ``top_k`` alternatives to report, ``max_pairs``, ``fit_config``, ``gradient``
        (a :class:`GradientConfig`), ``progress``.
    Returns:
      A :class:`ProjectionResult`.
    Raises:
      ValueError / ptool_jax.CloudError: bad cloud, mass, task, mode or weights.
    """
    return project_tasks(cloud, [task], mass, n_seeds=n_seeds, n_radii=n_radii, weights=weights, mode=mode,
                         seed=seed, **kwargs)[0]


class CandidateScores(NamedTuple):
    """Every candidate p-tool of one cloud with its fit score and task outputs (``K`` candidates)."""

    vectors: np.ndarray  # (K, 25) p-tools (canonical frame)
    features: np.ndarray  # (K, 31) task-function inputs
    fit: np.ndarray  # (K,) m, union fit score (lower is better)
    grasp: np.ndarray  # (K,) int, seeded SQ of the grasp part
    action: np.ndarray  # (K,) int, seeded SQ of the action part (== grasp: single part)
    raw: dict[str, np.ndarray]  # task -> (K,) task output, clipped to the output bounds
    in_domain: dict[str, np.ndarray]  # task -> (K,) bool, candidates voted on (voted_on)
    action_cap: np.ndarray  # (K,) bool, action part the cap of a solid (not voted on for CAVITY_TASKS)


def score_candidates(cloud, tasks: Sequence[str | TaskFunctionLike], mass: float, *, n_seeds: int = 20,
                     n_radii: int = 10, seed: int = 0, max_pairs: int = 2000,
                     fit_config: pt.FitConfig = pt.FitConfig(), progress: bool = False) -> CandidateScores:
    """All candidates that :func:`project_tasks` votes on, before the vote (same seed, same
    candidates): for studies of the vote itself, e.g. its weights
    (``benchmarks/vote_weights.py``). Arguments as for :func:`project`."""
    points, normals, m, _ = _check_inputs(cloud, mass, "random", DEFAULT_WEIGHTS, n_seeds, n_radii)
    resolved, shared, _ = _setup(points, normals, tasks, m, n_seeds, n_radii, seed, fit_config, max_pairs,
                                 progress, caps=True)
    c = shared.candidates
    raw, dom = {}, {}
    for name, tf in resolved:
        raw[name], dom[name], _ = _vote_mask(name, tf, shared)
    return CandidateScores(c.vectors, c.features, c.fit, c.grasp, c.action, raw, dom, shared.caps[c.action])
