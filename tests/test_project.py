"""Projection: seeding, candidate scoring, the vote, gradient refinement, input checks, datasets."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ptool_jax as pt
import project
from conftest import new_programs
from project import _candidates as C

HANDLE = pt.Superquadric.create(scale=(0.015, 0.015, 0.12), shape=(0.5, 1.0))
HEAD = pt.Superquadric.create(scale=(0.02, 0.02, 0.05), shape=(0.3, 0.3), euler_zyz=(0.0, np.pi / 2, 0.0),
                              centre=(0.0, 0.0, 0.14))
SMALL = dict(n_seeds=6, n_radii=5)  # 30 seeded clouds: enough for a two-part tool, quick to fit
# (every projection test, and the demo test's 3 seeds x 10 radii, fits 30 clouds: one block size,
# 4 per call on 2 cores, and one compilation of each candidate-scoring program serve them all)


def _cloud(seed=0, n=800):
    k1, k2 = jax.random.split(jax.random.key(seed))
    return np.concatenate([np.asarray(pt.sample_surface(HANDLE, k1, n).points),
                           np.asarray(pt.sample_surface(HEAD, k2, n).points)]), np.repeat([0, 1], n)


class ReachTask:
    """A differentiable stand-in task function: prefers a long grasp->action vector and the
    mass far from the grasp (so holding the handle beats holding the head)."""

    task = "hammering_nail"

    def predict(self, f):
        f = jnp.asarray(f)
        return 10.0 * jnp.linalg.norm(f[..., 18:21], axis=-1) + 20.0 * jnp.linalg.norm(f[..., 25:28], axis=-1)

    def category(self, raw):
        return int(np.digitize(float(raw), [0.5, 1.5, 2.5]) + 1)


@pytest.fixture(scope="module")
def hammer():
    return _cloud()


@pytest.fixture(scope="module")
def result(hammer):
    pts, _ = hammer
    return project.project(pts, ReachTask(), 0.5, seed=0, **SMALL)


def test_a_second_cloud_builds_no_new_program(result):
    # the candidates' SQs were gathered with jnp indexing, which built 23 small programs for
    # every new candidate count, i.e. for every cloud of a dataset (1.2-2.5 s a tool, measured)
    other, _ = _cloud(seed=3, n=700)
    with new_programs() as programs:
        r = project.project(other, ReachTask(), 0.5, seed=0, **SMALL)
    assert r.n_candidates != result.n_candidates
    assert programs == []


def test_seed_regions_are_spheres_with_enough_points():
    pts, _ = _cloud(n=400)
    cfg = project.SeedConfig(n_seeds=5, n_radii=3, min_points=50)
    regions, seeds, radii = project.seed_regions(pts, np.random.default_rng(1), cfg)
    assert len(regions) == 15 and radii.shape == (5, 3)
    for k, r in enumerate(regions):
        s, j = divmod(k, 3)
        d = np.linalg.norm(pts[r] - pts[seeds[s]], axis=1)
        assert len(r) >= 50 and d.max() <= radii[s, j] + 1e-12
        # every point inside the sphere is in the region
        assert np.sum(np.linalg.norm(pts - pts[seeds[s]], axis=1) <= radii[s, j]) == len(r)
    again, _, _ = project.seed_regions(pts, np.random.default_rng(1), cfg)
    assert all(np.array_equal(a, b) for a, b in zip(regions, again))


def test_union_fit_prefers_the_pair_that_explains_the_tool():
    pts, _ = _cloud(n=500)
    wrong = HEAD.replace(centre=jnp.array([0.0, 0.0, -0.05]))
    from ptool_jax._superquadric import stack

    sqs = stack([HANDLE, HEAD, wrong])
    mask = jnp.ones(len(pts))
    d, e = C.distance_table(jnp.asarray(pts), mask, sqs, jax.random.key(0))
    gi = jnp.array([0, 1, 0, 0, 1])
    aj = jnp.array([1, 0, 0, 2, 1])
    s = np.asarray(C.pair_fit_scores(d, e, mask, gi, aj))
    assert s[0] == pytest.approx(s[1])  # union is symmetric
    assert s[0] < min(s[2], s[3], s[4])  # the true pair beats a part alone and a wrong pair
    assert s[0] < 0.01  # a few mm: the sample spacing
    # the differentiable score used by the gradient mode is the same quantity
    u = float(project.union_fit(HANDLE, HEAD, jnp.asarray(pts), mask, jax.random.key(1)))
    assert u == pytest.approx(s[0], rel=0.25)


def test_union_fit_value_and_gradient_equal_the_full_distance_matrix():
    """union_fit differentiates only each point's (sample's) nearest match: its value and
    gradient must equal autodiff through the whole distance matrix on the same samples."""
    from ptool_jax._sampling import _sample_points

    pts, _ = _cloud(n=300)
    pts = pts + np.array([0.4, -0.2, 0.9])  # away from the origin, as a scan would be
    P = jnp.asarray(pts)
    mask = jnp.asarray((np.arange(len(pts)) % 7 != 0).astype(float))  # some padded rows
    key = jax.random.key(3)
    g0, a0 = (sq.replace(centre=sq.centre + jnp.array([0.4, -0.2, 0.9])) for sq in (HANDLE, HEAD))

    def brute(g, a):
        kg, ka = jax.random.split(key)
        S = jnp.concatenate([_sample_points(g, kg, 256, C.SCORE_GRID, None),
                             _sample_points(a, ka, 256, C.SCORE_GRID, None)])
        d2 = jnp.sum((P[:, None, :] - S[None]) ** 2, -1)
        d_p = jnp.sqrt(jnp.min(d2, 1) + 1e-12)
        d_s = jnp.sqrt(jnp.min(jnp.where(mask[:, None] > 0, d2, 1e6), 0) + 1e-12)
        return jnp.sum(mask * d_p) / jnp.sum(mask) + jnp.mean(d_s)

    def as_fn(f):  # of the continuous parameters (scale, shape, centre) of both parts
        return lambda x: f(g0.replace(scale=x[0:3], shape=x[3:5], centre=x[5:8]),
                           a0.replace(scale=x[8:11], shape=x[11:13], centre=x[13:16]))

    x = jnp.concatenate([g0.scale, g0.shape, g0.centre, a0.scale * 1.1, a0.shape, a0.centre + 0.003])
    ours = as_fn(lambda g, a: project.union_fit(g, a, P, mask, key))
    ref = as_fn(brute)
    assert float(ours(x)) == pytest.approx(float(ref(x)), rel=1e-6)
    np.testing.assert_allclose(np.asarray(jax.grad(ours)(x)), np.asarray(jax.grad(ref)(x)), rtol=1e-5, atol=1e-8)
    assert float(jnp.linalg.norm(jax.grad(ours)(x))) > 0.1  # the moved head gives a real gradient


def test_the_score_says_its_scale(result, capsys):
    """A task function trained on log(1 + output) gives scores on that scale: the result, its
    JSON and the printed line say so (ReachTask has no ``output``: task units)."""
    from project._dataset import result_to_dict
    from project.cli import _print_result

    assert result.score_scale == "raw" and result_to_dict(result)["score_scale"] == "raw"
    _print_result(result, 100)
    assert f"score {result.score:.4g}, fit" in capsys.readouterr().out
    logged = result._replace(score_scale="log1p")
    _print_result(logged, 100)
    assert f"score {result.score:.4g} (log1p: log(1 + the task's output)), fit" in capsys.readouterr().out
    assert result_to_dict(logged)["score_scale"] == "log1p"


def test_project_finds_handle_and_head(hammer, result):
    pts, seg = hammer
    r = result
    assert not r.single_part
    # the task prefers holding the handle and acting with the heavy head; regions follow the parts
    g = np.bincount(seg[r.grasp_indices], minlength=2)
    a = np.bincount(seg[r.action_indices], minlength=2)
    assert g[0] > 3 * g[1] and a[1] > 3 * a[0]
    assert r.category == ReachTask().category(r.score)
    assert r.fit_score < 0.02
    np.testing.assert_allclose(r.vector, np.asarray(r.ptool.to_vector()))
    assert r.mass == 0.5 and r.vector[24] == 0.5
    # the pose is a rigid transform that puts the grasp centre at the origin
    R = r.pose[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(r.pose[:3, :3] @ np.asarray(r.grasp_sq.centre) + r.pose[:3, 3], 0, atol=1e-9)
    # hammering: the action part's z axis ends up along the task's action vector (+x)
    Ra = R @ np.asarray(r.action_sq.rotation)
    np.testing.assert_allclose(Ra[:, 2], [1, 0, 0], atol=1e-6)
    # centre of mass between the parts, on the cloud
    assert np.all(r.com >= pts.min(0) - 1e-3) and np.all(r.com <= pts.max(0) + 1e-3)
    assert len(r.alternatives) == 5 and all(a.vote <= r.vote + 1e-12 for a in r.alternatives)


def test_regions_are_the_points_nearest_each_part(hammer):
    """The regions on the cloud: points within 3x the median distance (at least 5 mm) of the
    nearer part, each to the part it is nearer to; checked against brute-force distances."""
    from project._project import _regions_on_cloud

    pts, _ = hammer
    pts = np.concatenate([pts, [[0.3, 0.3, 0.3]]])  # a far point belongs to neither
    key = jax.random.key(5)
    gi, ai = _regions_on_cloud(pts, HANDLE, HEAD, False, key)
    kg, ka = jax.random.split(key)
    d = [np.sqrt(((pts[:, None] - np.asarray(pt.sample_surface(s, k, 512).points)[None]) ** 2).sum(-1)).min(1)
         for s, k in ((HANDLE, kg), (HEAD, ka))]
    near = np.minimum(*d) <= max(3 * np.median(np.minimum(*d)), 0.005)
    np.testing.assert_array_equal(gi, np.flatnonzero(near & (d[0] <= d[1])))
    np.testing.assert_array_equal(ai, np.flatnonzero(near & (d[1] < d[0])))
    assert len(pts) - 1 not in gi and len(pts) - 1 not in ai
    same, _ = _regions_on_cloud(pts, HANDLE, HEAD, True, key)
    np.testing.assert_array_equal(same, np.flatnonzero(near))


def test_result_times_every_stage(result):
    s = result.seconds
    assert {"seed_and_fit", "candidates", "task_function", "refine", "result"} <= set(s)
    assert all(v >= 0 for v in s.values())
    assert s["total"] == pytest.approx(sum(v for k, v in s.items() if k != "total"))


def test_project_is_deterministic_and_translation_equivariant(hammer, result):
    pts, _ = hammer
    again = project.project(pts, ReachTask(), 0.5, seed=0, **SMALL)
    np.testing.assert_array_equal(again.vector, result.vector)
    shift = np.array([0.3, -0.2, 0.1])
    moved = project.project(pts + shift, ReachTask(), 0.5, seed=0, **SMALL)
    # the p-tool does not depend on where the tool is (float32 solver: ~1e-4 m); compare
    # frame-free quantities (a round handle's x/y axes may swap, turning the canonical frame)
    v, w = moved.vector, result.vector
    np.testing.assert_allclose(np.sort(v[0:3]), np.sort(w[0:3]), atol=2e-3)
    np.testing.assert_allclose(np.sort(v[9:12]), np.sort(w[9:12]), atol=2e-3)
    assert np.linalg.norm(v[18:21]) == pytest.approx(np.linalg.norm(w[18:21]), abs=2e-3)
    assert moved.score == pytest.approx(result.score, rel=1e-2)
    np.testing.assert_allclose(moved.com, result.com + shift, atol=2e-3)


def test_weights_fit_only_picks_the_best_fit(hammer):
    pts, _ = hammer
    r = project.project(pts, ReachTask(), 0.5, seed=0, weights=(1.0, 0.0), **SMALL)
    assert all(a.fit_score >= r.fit_score - 1e-12 for a in r.alternatives)


def test_score_candidates_are_what_project_votes_on(hammer, result):
    """``score_candidates`` exposes the same candidates (same seed): the vote's argmax over
    them is project's answer; and a larger task weight never picks a lower task output."""
    pts, _ = hammer
    s = project.score_candidates(pts, [ReachTask()], 0.5, seed=0, **SMALL)
    raw, ins = s.raw["hammering_nail"], s.in_domain["hammering_nail"]
    assert len(s.fit) == len(raw) == len(s.vectors) == result.n_candidates and ins.all()
    best = int(np.argmax(project.vote(s.fit, raw, project.DEFAULT_WEIGHTS)))
    np.testing.assert_allclose(s.vectors[best], result.vector, atol=1e-9)
    assert raw[best] == pytest.approx(result.score)
    chosen = [raw[np.argmax(project.vote(s.fit, raw, (1.0, w)))] for w in (0.0, 0.25, 0.5, 1.0, 2.0, 8.0)]
    assert np.all(np.diff(chosen) >= 0) and chosen[-1] > chosen[0]
    fits = [s.fit[np.argmax(project.vote(s.fit, raw, (1.0, w)))] for w in (0.0, 0.25, 0.5, 1.0, 2.0, 8.0)]
    assert np.all(np.diff(fits) >= 0)  # ... paid for with a worse fit


class ScoopTask(ReachTask):
    """A stand-in scooping task function: wants a superparaboloid action part (the feature
    layout's action ``t``, -1) above all, then reach."""

    task = "scooping_grains"

    def predict(self, f):
        f = jnp.asarray(f)
        return 10.0 * (f[..., 17] < -0.5) + super().predict(f)


DOME = pt.Superquadric.create(scale=(0.03, 0.03, 0.04), shape=(1.0, 1.0), euler_zyz=(0.0, np.pi, 0.0),
                              centre=(0.0, 0.0, 0.16), kind=pt.SUPERPARABOLOID)


def test_scooping_does_not_vote_for_the_cap_of_a_solid():
    """A handle ending in a superparaboloid dome. With the solid's outward normals the dome
    is a cap: the scooping vote leaves out the candidates whose action part is a cap (all of
    them superparaboloids), and the winner is not one of them. With the dome's normals flipped
    (the inner wall of a bowl) fewer are left out (the caps fitted to the handle's end) and the
    winner is the superparaboloid the task wants; without normals, or with normals the loader
    estimated, none is. Other tasks vote on every candidate."""
    k1, k2 = jax.random.split(jax.random.key(5))
    h, d = pt.sample_surface(HANDLE, k1, 800), pt.sample_surface(DOME, k2, 800)
    pts = np.concatenate([np.asarray(h.points), np.asarray(d.points)])
    solid = np.concatenate([np.asarray(h.normals), np.asarray(d.normals)])
    bowl = np.concatenate([np.asarray(h.normals), -np.asarray(d.normals)])
    clouds = {"points": pts, "solid": pt.PointCloud(pts, solid, None, None, None),
              "bowl": pt.PointCloud(pts, bowl, None, None, None),
              "estimated": pt.PointCloud(pts, solid, None, None, None, normals_estimated=True)}
    s = {k: project.score_candidates(c, [ScoopTask(), ReachTask()], 0.5, seed=0, **SMALL) for k, c in clouds.items()}
    dropped = {k: ~v.in_domain["scooping_grains"] for k, v in s.items()}
    assert not dropped["points"].any() and not dropped["estimated"].any()
    assert all(v.in_domain["hammering_nail"].all() for v in s.values())
    assert np.all(dropped["bowl"] <= dropped["solid"]) and dropped["solid"].sum() > dropped["bowl"].sum()
    assert np.all(s["solid"].vectors[dropped["solid"], 17] == -1.0)
    np.testing.assert_array_equal(s["solid"].raw["scooping_grains"], s["points"].raw["scooping_grains"])
    r = {k: project.project(c, ScoopTask(), 0.5, seed=0, **SMALL) for k, c in clouds.items() if k != "estimated"}
    assert r["points"].vector[17] == -1.0 and r["bowl"].vector[17] == -1.0
    won = np.flatnonzero(np.all(np.abs(s["solid"].vectors - r["solid"].vector) < 1e-9, axis=1))
    assert len(won) and not dropped["solid"][won].any()


def test_gradient_mode_never_lowers_the_vote(hammer, result):
    pts, _ = hammer
    g = project.project(pts, ReachTask(), 0.5, seed=0, mode="gradient",
                        gradient=project.GradientConfig(top_k=3, steps=15), **SMALL)
    assert g.vote >= result.vote - 1e-9
    assert g.mode == "gradient" and np.isfinite(g.score)


def test_capped_task_term_gives_no_reason_to_pass_the_best_random_output():
    """With the fit weight 0 and the start already at the top of the random candidates' task
    range, the capped objective (headroom 0) cannot rise: the start is returned unchanged. With
    the cap lifted (headroom inf), the same refinement climbs the task output past that range."""
    from ptool_jax._superquadric import stack

    pts, _ = _cloud(n=300)
    task = ReachTask()
    raw0 = float(task.predict(pt.PTool.from_superquadrics(HANDLE, HEAD, 0.5).features()[None])[0])
    common = dict(weights=(0.0, 1.0), task_range=(raw0 - 1.0, raw0), fit_range=(0.0, 0.01))
    runs = {h: project.refine(stack([HANDLE]), stack([HEAD]), 0.5, task.predict, pts, np.ones(len(pts)),
                              jax.random.key(0), config=project.GradientConfig(steps=10, headroom=h), **common)
            for h in (0.0, float("inf"))}
    capped, free = runs[0.0], runs[float("inf")]
    assert capped.raw[0] == pytest.approx(raw0, abs=1e-9) and capped.vote[0] == pytest.approx(1.0)
    np.testing.assert_allclose(np.asarray(capped.action.centre[0]), np.asarray(HEAD.centre), atol=1e-12)
    assert free.raw[0] > raw0 + 0.01 and free.vote[0] > 1.0


def test_a_shipped_task_function_refines_through_the_storable_program_with_the_same_result():
    """A ``TaskFunction``'s own ``predict`` takes the program with the GP as an argument (so it
    can be stored across processes); any other function the static one: same refinement."""
    from ptool_jax._superquadric import stack
    from project import _gradient
    from train import TaskFunction

    tf = TaskFunction.load("hammering_nail")
    wrapped = lambda F: tf.predict(F)  # noqa: E731
    assert _gradient._shipped_model(tf.predict) is not None and _gradient._shipped_model(wrapped) is None
    pts, _ = _cloud(n=300)
    runs = [project.refine(stack([HANDLE]), stack([HEAD]), 0.5, f, pts, np.ones(len(pts)), jax.random.key(1),
                           weights=(1.0, 0.25), task_range=(0.0, 0.01), fit_range=(0.0, 0.01),
                           config=project.GradientConfig(steps=3, n_samples=64))
            for f in (tf.predict, wrapped)]
    for field in ("raw", "fit", "vote"):
        np.testing.assert_allclose(getattr(runs[0], field), getattr(runs[1], field), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(runs[0].action.centre), np.asarray(runs[1].action.centre), atol=1e-12)
    assert not np.allclose(np.asarray(runs[0].action.centre), np.asarray(HEAD.centre))  # it did move


def test_objective_gradient_matches_finite_differences():
    pts, _ = _cloud(n=300)
    task = ReachTask()
    P, mask = jnp.asarray(pts), jnp.ones(len(pts))

    def objective(c):
        a = HEAD.replace(centre=c)
        raw = task.predict(pt.PTool.from_superquadrics(HANDLE, a, 0.5).features()[None])[0]
        return raw - 10.0 * project.union_fit(HANDLE, a, P, mask, jax.random.key(0))

    c0 = jnp.asarray(HEAD.centre) + jnp.array([0.003, -0.002, 0.004])
    g = np.asarray(jax.grad(objective)(c0))
    eps = 1e-6
    fd = np.array([(objective(c0.at[i].add(eps)) - objective(c0.at[i].add(-eps))) / (2 * eps) for i in range(3)])
    np.testing.assert_allclose(g, fd, rtol=0.05, atol=0.05)


@pytest.mark.parametrize("kwargs, match", [
    (dict(mass=0.0), "mass"), (dict(mass=-1.0), "mass"), (dict(mass=float("nan")), "mass"),
    (dict(mass=None), "mass"), (dict(task="juggling"), "unknown task"), (dict(mode="annealing"), "mode"),
    (dict(weights=(0, 0)), "weights"),
])
def test_bad_inputs_are_clear_errors(kwargs, match):
    pts, _ = _cloud(n=200)
    args = dict(cloud=pts, task=ReachTask(), mass=0.5)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        project.project(args.pop("cloud"), args.pop("task"), args.pop("mass"), **args)


def test_too_small_or_broken_clouds_are_clear_errors():
    pts, _ = _cloud(n=200)
    with pytest.raises(pt.CloudError, match="at least"):
        project.project(pts[:60], ReachTask(), 0.5)
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(pt.CloudError):
        project.project(bad, ReachTask(), 0.5)
    with pytest.raises(pt.CloudError):
        project.project("/nonexistent/tool.ply", ReachTask(), 0.5)


def test_dataset_and_evaluate_resume(tmp_path):
    import trimesh

    d = tmp_path / "set"
    (d / "clouds").mkdir(parents=True)
    pts, _ = _cloud(n=300)
    for name, s in (("long", 1.0), ("short", 0.5)):
        trimesh.PointCloud(pts * np.array([1, 1, s])).export(d / "clouds" / f"{name}.ply")
    (d / "labels_hammering_nail.csv").write_text("tool,mass_kg,score\nlong,0.5,4\nshort,0.5,1\n")
    out = tmp_path / "eval"
    s = project.evaluate(d, out_dir=out, progress=False, plots=True, **SMALL,
                         task_functions={"hammering_nail": ReachTask()})
    assert set(s) >= {"overall", "tasks", "baselines"}
    m = s["tasks"]["hammering_nail"]
    for k in ("metric1", "accuracy", "balanced_accuracy", "spearman", "selection_hit", "seconds"):
        assert k in m
    # the longer tool reaches further: ranked first
    assert m["tools"]["long"]["score"] > m["tools"]["short"]["score"] and m["selection_hit"]
    assert (out / "report.md").is_file() and (out / "confusion.png").stat().st_size > 1000
    assert json.loads((out / "summary.json").read_text())["overall"]["metric1"] == s["overall"]["metric1"]
    # resume: the per-tool files are reused, not recomputed
    files = sorted((out / "results").glob("*.json"))
    stamps = [f.stat().st_mtime_ns for f in files]
    paths = [d / "clouds" / "long.ply", d / "clouds" / "short.ply"]
    tf = ReachTask()
    project.project_dataset(paths, [tf], [0.5, 0.5], tmp_path / "ds", progress=False, **SMALL)
    st = [f.stat().st_mtime_ns for f in sorted((tmp_path / "ds").glob("*.json"))]
    project.project_dataset(paths, [tf], [0.5, 0.5], tmp_path / "ds", progress=False, **SMALL)
    assert st == [f.stat().st_mtime_ns for f in sorted((tmp_path / "ds").glob("*.json"))]
    assert len(files) == 2 and len(stamps) == 2
    # a changed task function (retrained, new thresholds: a new fingerprint) is not served from the cache
    tf.fingerprint = lambda: "retrained"
    project.project_dataset(paths, [tf], [0.5, 0.5], tmp_path / "ds", progress=False, **SMALL)
    assert all(a != b for a, b in zip(st, [f.stat().st_mtime_ns for f in sorted((tmp_path / "ds").glob("*.json"))]))
