"""Tests of the task functions (train): GP, elimination, balancing, TaskFunction, pipeline."""

from __future__ import annotations

import json
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train
from train import _gp

RELEVANT = (3, 10, 20)  # grasp_e1, action_a2, ga_z


def _known(F: np.ndarray) -> np.ndarray:
    return np.sin(2.0 * F[:, 3]) + np.cos(2.0 * F[:, 10]) + np.sin(2.0 * F[:, 20] + 1.0)


def _random_ptools(rng: np.random.Generator, n: int, clusters: int = 0) -> np.ndarray:
    """Valid synthetic p-tool vectors ``(n, 25)`` (superellipsoids, not bent)."""
    v = np.zeros((n, 25))
    for off in (0, 9):
        v[:, off:off + 3] = rng.uniform(0.01, 0.08, (n, 3))
        v[:, off + 3:off + 5] = rng.uniform(0.2, 1.5, (n, 2))
        v[:, off + 5:off + 7] = rng.uniform(-0.3, 0.3, (n, 2))
    v[:, 18:21] = rng.uniform(-0.1, 0.1, (n, 3))
    v[:, 21:24] = rng.uniform(-3.0, 3.0, (n, 3))
    v[:, 24] = rng.uniform(0.1, 1.0, n)
    if clusters:  # a few tight clusters, so close pairs exist
        centres = v[rng.integers(0, n, clusters)]
        v = centres[rng.integers(0, clusters, n)] + 0.02 * (v - v.mean(0))
    return v


@pytest.fixture(scope="module")
def synthetic():
    """A GP fitted on a known function of 3 of 31 standardised inputs, with elimination."""
    rng = np.random.default_rng(0)
    n, d = 200, 31
    F = rng.uniform(-2.0, 2.0, (n, d))
    y = _known(F) + 0.02 * rng.normal(size=n)
    st = train.standardise(F, y)
    Xs, ys = (F - st.x_mean) / st.x_std, (y - st.y_mean) / st.y_std
    res = train.eliminate_dimensions(jax.random.key(0), Xs, ys, config=train.FitConfig(max_subset=200, steps=100))
    tf = train.build_task_function(res.fit.params, res.kept, F, y, st, (-1.0, 0.0, 1.0), {"task": "synthetic"})
    return F, y, res, tf


def test_matmul_kernel_matches_tinygp_linear_expsquared():
    rng = np.random.default_rng(1)
    X, y = rng.normal(size=(20, 3)), rng.normal(size=20)
    p = jax.tree.map(jnp.asarray, _gp.init_params(3, ell=1.3))
    p["log_ell"] = p["log_ell"] + jnp.linspace(-0.5, 0.5, 3)

    def both(q):
        la, ga = jax.value_and_grad(lambda r: train.build_gp(r, X).log_probability(y))(q)
        lb, gb = jax.value_and_grad(lambda r: train.build_gp(r, X, matmul=False).log_probability(y))(q)
        return la, lb, ga["log_ell"], gb["log_ell"]

    la, lb, ga, gb = jax.jit(both)(p)
    np.testing.assert_allclose(la, lb, rtol=1e-10)
    np.testing.assert_allclose(ga, gb, rtol=1e-7, atol=1e-10)


def test_gp_recovers_known_function_and_keeps_exactly_relevant_dims(synthetic):
    F, y, res, tf = synthetic
    assert sorted(res.kept.tolist()) == sorted(RELEVANT)
    assert np.all(res.importance >= 1.0)
    assert len(res.history) >= 2 and res.history[-1].dropped.size == 0
    Ft = np.random.default_rng(5).uniform(-1.8, 1.8, (200, 31))
    err = np.asarray(tf.predict(Ft)) - _known(Ft)
    assert np.sqrt(np.mean(err**2)) < 0.1 * np.std(_known(Ft))


def test_save_load_round_trip_identical(synthetic, tmp_path):
    _, _, _, tf = synthetic
    path = tf.save(tmp_path / "tf.npz")
    tf2 = train.TaskFunction.load(str(path))
    Ft = np.random.default_rng(2).uniform(-2, 2, (50, 31))
    np.testing.assert_array_equal(np.asarray(tf.predict(Ft)), np.asarray(tf2.predict(Ft)))
    assert tf2.metadata == json.loads(json.dumps(tf.metadata))
    np.testing.assert_array_equal(tf2.kept, tf.kept)
    np.testing.assert_array_equal(tf2.category(np.array([-2.0, -1.0, 0.5, 3.0])), [1, 2, 3, 4])
    # the fingerprint survives the round trip and changes with the thresholds
    assert tf2.fingerprint() == tf.fingerprint()
    tf2.thresholds = tf2.thresholds + 0.1
    assert tf2.fingerprint() != tf.fingerprint()


def test_gradients_match_finite_differences(synthetic):
    _, _, _, tf = synthetic
    x = jnp.asarray(np.random.default_rng(3).uniform(-1.5, 1.5, 31))
    f = lambda z: tf.predict(z)  # noqa: E731
    g = jax.grad(f)(x)
    h = 1e-6
    fd = np.array([(f(x.at[i].add(h)) - f(x.at[i].add(-h))) / (2 * h) for i in range(31)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(jax.jacfwd(f)(x), g, rtol=1e-10, atol=1e-12)
    assert np.all(np.asarray(g)[np.setdiff1d(np.arange(31), tf.kept)] == 0)


def test_predict_batches_chunks_and_shapes(synthetic):
    _, _, _, tf = synthetic
    F = np.random.default_rng(4).uniform(-2, 2, (6, 5, 31))
    full = np.asarray(tf.predict(F))
    assert full.shape == (6, 5)
    np.testing.assert_allclose(np.asarray(tf.predict(F, chunk=7)), full, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(tf.predict(F[0, 0])), full[0, 0], rtol=1e-10)
    np.testing.assert_allclose(np.asarray(tf.predict(F, precision="float32")), full, atol=2e-3 * np.std(full))
    with pytest.raises(ValueError, match=r"\(\.\.\., 31\)"):
        tf.predict(np.zeros((3, 25)))


def test_second_predict_call_does_not_recompile(synthetic, tmp_path):
    _, _, _, tf = synthetic
    F = np.random.default_rng(6).uniform(-2, 2, (64, 31))
    tf.predict(F).block_until_ready()
    n = train.predict_features._cache_size()
    tf.predict(F + 0.1).block_until_ready()
    train.TaskFunction.load(str(tf.save(tmp_path / "a.npz"))).predict(F).block_until_ready()  # same shapes
    assert train.predict_features._cache_size() == n


def test_variance_small_at_training_points(synthetic):
    F, _, _, tf = synthetic
    v_train = tf.predict_variance(F[:5])
    v_far = tf.predict_variance(np.full((1, 31), 8.0))
    assert np.all(v_train < 0.05 * v_far[0])


def test_balancing_count_uniform_and_valid():
    rng = np.random.default_rng(7)
    V = _random_ptools(rng, 300, clusters=30)
    thr = tuple(np.quantile(V[:, 11], [0.25, 0.5, 0.75]))
    br = train.balanced_candidates(jax.random.key(1), V, lambda v: np.asarray(v[:, 11]), thr, n=800,
                                   samples_per_pair=20)
    assert br.vectors.shape == (800, 25)
    assert br.counts.sum() == 800 and br.counts.min() > 0
    assert br.counts.max() <= 1.05 * br.counts.min()
    assert np.all(train.valid_ptools(br.vectors))
    np.testing.assert_array_equal(train.categorise(br.vectors[:, 11], thr), br.categories)


def test_valid_ranges_reject_bad_ptools():
    v = _random_ptools(np.random.default_rng(8), 6)
    v[1, 3] = 2.5  # e1 out of range
    v[2, 0] = -0.01  # negative scale
    v[3, 8] = -0.5  # not a kind
    v[4, 16] = 0.001  # bending radius smaller than a1
    v[5, 24] = 0.0  # massless
    np.testing.assert_array_equal(train.valid_ptools(v), [True, False, False, False, False, False])


def test_draw_balanced_warns_when_a_category_is_short():
    cats = np.array([1] * 10 + [2] * 500 + [3] * 500 + [4] * 500)
    with pytest.warns(UserWarning, match="not enough candidates"):
        idx, msgs = train.draw_balanced(jax.random.key(0), cats, 400)
    assert idx.size == 400 and np.sum(cats[idx] == 1) == 10 and msgs


def test_label_resumable_resumes(tmp_path):
    V = _random_ptools(np.random.default_rng(9), 10)
    calls = []

    def flaky(v):
        calls.append(len(v))
        if len(calls) == 2:
            raise RuntimeError("simulator crashed")
        return v[:, 0] * 10, v[:, 0] > 0.07

    ck = tmp_path / "labels.npz"
    with pytest.raises(RuntimeError):
        train.label_resumable(V, flaky, ck, chunk=4)
    out, failed = train.label_resumable(V, flaky, ck, chunk=4)
    assert calls == [4, 4, 4, 2]  # the first chunk was not relabelled
    np.testing.assert_array_equal(failed, V[:, 0] > 0.07)
    assert np.all(np.isnan(out[failed])) and np.allclose(out[~failed], V[~failed, 0] * 10)


def test_sim_pipeline_with_synthetic_labeller(tmp_path):
    """The one-call hammering path: labels='sim' with an injected labeller, balancing, resume."""
    rng = np.random.default_rng(10)
    V = _random_ptools(rng, 100, clusters=12)
    n_calls = []

    def labeller(v):
        n_calls.append(len(v))
        out = 100.0 * v[:, 11] + v[:, 24]  # action a3 (m) and mass (kg)
        return out, v[:, 0] < 0.012  # a few "failed" runs

    kw = dict(labeller=labeller, vectors=V, out_dir=tmp_path, n_balanced=60, thresholds=(3.0, 5.0, 7.0),
              samples_per_pair=10, config=train.FitConfig(optimizer="adam", steps=60, max_subset=100),
              progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = train.train_task("hammering_nail", "sim", **kw)
    assert (tmp_path / "hammering_nail.npz").is_file()
    assert 11 in r.kept and r.n_balanced > 0 and r.n_failed == int(np.sum(V[:, 0] < 0.012))
    assert r.holdout_rmse < 0.5 * r.baseline_rmse
    tf = train.TaskFunction.load(str(r.path))
    assert tf.metadata["label_source"] == "sim" and tf.metadata["balancing"]["n_labelled"] == r.n_balanced
    from sims_mjx.tasks import hammering_nail

    assert tf.metadata["scene_version"] == getattr(hammering_nail, "SCENE_VERSION", 1)  # which scene labelled it
    calls = len(n_calls)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r2 = train.train_task("hammering_nail", "sim", **kw)  # resumes: labels from the checkpoints
    assert len(n_calls) == calls
    np.testing.assert_allclose(r2.holdout_pred, r.holdout_pred, rtol=1e-9, atol=1e-12)


def test_log1p_output_trains_on_log_counts_with_thresholds_on_that_scale(tmp_path):
    """``output="log1p"``: the GP fits log(1 + count), its thresholds are the count thresholds on
    that scale, the model says so, a failure stays dropped, and a bad scale is refused."""
    rng = np.random.default_rng(3)
    V = _random_ptools(rng, 80)
    counts = np.round(np.expm1(40.0 * V[:, 10]))  # action a2 0.01-0.08 m -> 0..24 "grains"
    failed = V[:, 24] < 0.15

    def labeller(v):
        idx = [int(np.flatnonzero(np.all(V == x, axis=1))[0]) for x in v]
        return counts[idx], failed[idx]

    kw = dict(labeller=labeller, vectors=V, balance=False, thresholds=(1.0, 3.0, 8.0), progress=False,
              config=train.FitConfig(optimizer="adam", steps=80, max_subset=80))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = train.train_task("scooping_grains", "sim", out_dir=tmp_path, output="log1p", **kw)
    tf = train.TaskFunction.load(str(r.path))
    assert tf.output == "log1p" and train.TaskFunction.load("hammering_nail").output == "raw"
    np.testing.assert_allclose(tf.thresholds, np.log1p([1.0, 3.0, 8.0]))
    ok = ~failed
    assert r.n_failed == int(failed.sum())
    assert set(np.round(np.expm1(r.holdout_true), 6)) <= set(counts[ok])  # log counts, not counts
    assert r.holdout_rmse < 0.5 * r.baseline_rmse and 10 in r.kept
    pred = np.asarray(tf.predict_ptools(V[ok]))
    assert np.corrcoef(pred, np.log1p(counts[ok]))[0, 1] > 0.95
    np.testing.assert_array_equal(tf.category(pred), train.categorise(pred, np.log1p([1.0, 3.0, 8.0])))
    np.testing.assert_allclose(train.transform_output([-2.0, 0.0, np.nan, 9.0], "log1p"),
                               [0.0, 0.0, np.nan, np.log(10.0)])
    with pytest.raises(ValueError, match="output must be one of raw, log1p"):
        train.train_task("scooping_grains", "sim", output="sqrt", **kw)


# ------------------------------------------------------------------------- shared data


def test_gazebo_set_checks_and_drops_failures(data_dir):
    s = train.gazebo_set("cutting_lasagna", data_dir)
    assert s.vectors.shape == (1564, 25) and s.features.shape == (1564, 31)
    assert s.failed.sum() == 60 and np.all(np.isnan(s.outputs[s.failed]))
    assert np.all(np.isfinite(s.outputs[~s.failed]))
    with pytest.raises(ValueError, match="no Gazebo outputs"):
        train.gazebo_set("hammering_nail", data_dir)


@pytest.mark.parametrize("task", train.TASK_NAMES)
def test_shipped_models_load_and_predict(task):
    tf = train.TaskFunction.load(task)  # every task ships a model: assessment works without data
    source = tf.metadata["label_source"]
    assert tf.task == task and source in ("gazebo", "sim")
    assert np.all(np.diff(tf.thresholds) > 0)
    if "threshold_calibration" not in tf.metadata:  # else recalibrated on ToolWeb at the tool level
        np.testing.assert_allclose(tf.thresholds, train.thresholds_for(task, source))
    v = tf.x_train[:3]
    F = np.zeros((3, 31))
    F[:, tf.kept] = v
    raw = np.asarray(tf.predict(F))
    assert np.all(np.isfinite(raw))
    # on its own training inputs the model has full support, inside its output bounds
    np.testing.assert_allclose(tf.support(F), 1.0, atol=1e-9)
    lo, hi = tf.output_bounds()
    assert np.all((raw >= lo - 1e-9) & (raw <= hi + 1e-9))
    far = F.copy()
    far[:, tf.kept] = tf.x_train.max(0) + 50 * (tf.x_train.max(0) - tf.x_train.min(0) + 1e-3)
    assert np.all(tf.support(far) < 1e-3)


def test_elimination_guard_restores_dropped_dims():
    rng = np.random.default_rng(11)
    X = rng.normal(size=(60, 4))
    y = np.sin(2.0 * X[:, 0]) + 0.05 * rng.normal(size=60)
    cfg = train.FitConfig(optimizer="adam", learning_rate=0.1, steps=120)
    plain = train.eliminate_dimensions(jax.random.key(0), X, y, config=cfg)
    assert 0 in plain.kept and len(plain.kept) < 4
    guarded = train.eliminate_dimensions(jax.random.key(0), X, y, config=cfg, guard=-1e9)  # any refit "worse"
    assert guarded.kept.tolist() == [0, 1, 2, 3] and guarded.history[-1].dropped.size == 0
