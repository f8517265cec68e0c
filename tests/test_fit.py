"""Fitting: recovery of known superquadrics, robustness, batching invariances."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ptool_jax as pt
from conftest import new_programs, random_sq
from ptool_jax import _fit as F
from ptool_jax._fit import _fit_batch
from ptool_jax._metrics import surface_chamfer

N_PER_KIND = 20


def _clouds(sqs, n=1000, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i, sq in enumerate(sqs):
        p = np.asarray(pt.sample_surface(sq, jax.random.key(100 + i), n).points)
        out.append(p + noise * float(np.max(sq.scale)) * rng.uniform(-1, 1, p.shape))
    return out


def _errors(sqs, fits):
    return np.array([surface_chamfer(s, jax.tree.map(lambda v: v[i], fits.sq)) / float(np.max(s.scale))
                     for i, s in enumerate(sqs)])


@pytest.fixture(scope="module")
def recovered():
    rng = np.random.default_rng(7)
    out = {}
    for kind in ("plain", "tapered", "bent", "paraboloid"):
        sqs = [random_sq(rng, kind) for _ in range(N_PER_KIND)]
        fits = pt.fit_superquadrics(_clouds(sqs), 0)
        out[kind] = (sqs, fits, _errors(sqs, fits))
    return out


# Issue 2: >= 95% of noise-free full-view fits within 1% Chamfer, for every kind.
REQUIRED = {"plain": 0.95, "paraboloid": 0.95, "tapered": 0.95, "bent": 0.95}


@pytest.mark.parametrize("kind", list(REQUIRED))
def test_recovers_random_superquadrics(recovered, kind):
    sqs, fits, err = recovered[kind]
    assert np.mean(err < 0.01) >= REQUIRED[kind], f"{kind}: errors {np.sort(err)}"
    assert np.median(err) < 0.002


def test_fit_score_is_the_symmetric_distance_and_small_for_good_fits(recovered):
    sqs, fits, err = recovered["plain"]
    good = err < 0.01
    # D(P,S) + D(S,P) with 1000 points on a few-cm SQ is a few mm (sample spacing)
    rel = np.asarray(fits.fit_score) / np.array([float(np.max(s.scale)) for s in sqs])
    assert np.all(rel[good] < 0.15)
    assert np.all(np.asarray(fits.sub_scores)[np.arange(len(sqs)), np.asarray(fits.subfit)]
                  == pytest.approx(np.asarray(fits.fit_score)))


def test_paraboloids_are_recognised(recovered):
    _, fits, _ = recovered["paraboloid"]
    assert np.mean(np.asarray(fits.sq.kind) == pt.SUPERPARABOLOID) >= 0.9
    _, fits, _ = recovered["plain"]
    assert np.mean(np.asarray(fits.sq.kind) == pt.SUPERELLIPSOID) >= 0.9


def test_fits_degrade_gracefully_with_noise():
    rng = np.random.default_rng(3)
    sqs = [random_sq(rng, "plain") for _ in range(12)]
    medians = []
    for noise in (0.0, 0.02, 0.05):
        fits = pt.fit_superquadrics(_clouds(sqs, noise=noise, seed=1), 0)
        medians.append(np.median(_errors(sqs, fits)))
    assert medians[0] < medians[1] < medians[2]
    assert medians[2] < 0.05  # +-5% uniform noise: still within 5% of the size


def test_outliers_are_ignored():
    rng = np.random.default_rng(4)
    sqs = [random_sq(rng, "plain") for _ in range(10)]
    clouds = []
    for c, s in zip(_clouds(sqs), sqs):
        out = np.asarray(s.centre) + float(np.max(s.scale)) * rng.normal(size=(200, 3))
        clouds.append(np.concatenate([c, out]))
    err = _errors(sqs, pt.fit_superquadrics(clouds, 0))
    assert np.median(err) < 0.01


def test_padding_and_batching_do_not_change_a_fit():
    rng = np.random.default_rng(5)
    sqs = [random_sq(rng, "tapered") for _ in range(3)]
    clouds = _clouds(sqs, n=600)
    clouds[1] = clouds[1][:150]  # a small cloud padded with a mask in the batch
    together = pt.fit_superquadrics(clouds, 11)
    alone = pt.fit_superquadrics([clouds[1]], 11)
    # cloud i is fitted with fold_in(key, i): compare the batch's cloud 1 with a batch of one at index 0
    alone_same_key = pt.fit_superquadrics([clouds[0], clouds[1]], 11)
    np.testing.assert_allclose(together.sq.scale[1], alone_same_key.sq.scale[1], rtol=1e-6)
    assert int(together.n_points[1]) == 150 and int(alone.n_points[0]) == 150
    np.testing.assert_allclose(together.fit_score[1], alone_same_key.fit_score[1], rtol=1e-6)


def test_deterministic_and_no_recompilation_for_a_second_batch():
    rng = np.random.default_rng(6)
    clouds = _clouds([random_sq(rng, "plain") for _ in range(2)])
    a = pt.fit_superquadrics(clouds, 3, workers=1)
    before = _fit_batch._cache_size()
    b = pt.fit_superquadrics(clouds, 3, workers=1)
    c = pt.fit_superquadrics([clouds[1], clouds[0]], 4, workers=1)
    assert _fit_batch._cache_size() == before
    np.testing.assert_array_equal(np.asarray(a.sq.scale), np.asarray(b.sq.scale))
    assert c.sq.scale.shape == (2, 3)


def test_a_new_batch_size_compiles_nothing_once_its_block_size_has_been_compiled():
    # host-side jnp operations would compile per batch size (1.5-2 s a call, measured): the keys
    # come from one fixed-shape program, the blocks' outputs are joined in NumPy
    rng = np.random.default_rng(9)
    clouds = _clouds([random_sq(rng, "plain") for _ in range(7)], n=300)
    pt.fit_superquadrics(clouds[:6], 1)  # blocks of 4
    with new_programs() as programs:
        fits = {n: pt.fit_superquadrics(clouds[:n], 1) for n in (7, 5, 3)}
    assert programs == []
    # and the layout does not change a cloud's fit: cloud 2 is fitted with fold_in(key, 2) in each
    for n in (7, 5):
        np.testing.assert_allclose(np.asarray(fits[n].sq.scale[2]), np.asarray(fits[3].sq.scale[2]), rtol=1e-5)
        assert fits[n].fit_score.dtype == np.float64 and np.issubdtype(fits[n].subfit.dtype, np.integer)


def test_results_do_not_depend_on_the_number_of_workers():
    # 8 clouds: two blocks of 4, one after the other on one worker or side by side on two
    rng = np.random.default_rng(8)
    clouds = _clouds([random_sq(rng, "plain") for _ in range(8)], n=400)
    one = pt.fit_superquadrics(clouds, 2, workers=1)
    two = pt.fit_superquadrics(clouds, 2, workers=2)
    np.testing.assert_allclose(np.asarray(one.sq.scale), np.asarray(two.sq.scale), rtol=1e-6)


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_block_size_covers_the_batch_and_gives_every_core_a_block(workers):
    small = min(F.BLOCK_SIZES)
    for n in range(1, 1100):
        size = F._block_size(n, workers)
        n_blocks = -(-n // size)
        assert size in F.BLOCK_SIZES
        assert 0 <= n_blocks * size - n < size  # padding only in the last block
        # every core gets a block where the batch allows one
        assert n_blocks >= min(workers, -(-n // small))
        # no other block size would leave the busiest core fewer cloud slots
        busiest = -(-n_blocks // workers) * size
        # (blocks of 4, the slowest per cloud, only when no larger one fits a core's share)
        for b in F.BLOCK_SIZES:
            if small < b <= -(-n // workers):
                assert busiest <= -(-(-(-n // b)) // workers) * b
    # the projection's 200 clouds on 2 cores: 4 + 4 blocks of 25, no core a block behind
    assert F._block_size(200, 2) == 25 and F._block_size(1000, 2) == 25
    assert F._block_size(64, 2) == 16 and F._block_size(70, 2) == 16 and F._block_size(3, 2) == small
    assert all(F._block_size(n, w) > small for w in (1, 2, 3) for n in range(16 * w, 1100))


def test_a_cloud_in_a_vmapped_block_is_fitted_independently_of_its_companions():
    # 6 clouds on one worker run as blocks [0-3] and [4, 5, pad, pad] (the solver vmapped
    # over the block); clouds 0-2 alone share a block with a padding copy of cloud 0. The
    # same clouds and keys give the same fits whatever else is in the block: only fitting
    # the padding wastes work, never changes a result.
    rng = np.random.default_rng(9)
    clouds = _clouds([random_sq(rng, "plain") for _ in range(6)], n=400)
    block = pt.fit_superquadrics(clouds, 5, workers=1)
    alone = pt.fit_superquadrics(clouds[:3], 5, workers=1)
    np.testing.assert_allclose(np.asarray(block.fit_score[:3]), np.asarray(alone.fit_score), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(block.sq.scale[:3]), np.asarray(alone.sq.scale), rtol=1e-6)
    assert not np.allclose(np.asarray(block.sq.scale[4]), np.asarray(block.sq.scale[0]))  # not the padding's fit


@pytest.mark.parametrize(
    "bad, msg",
    [
        (np.zeros((0, 3)), "empty"),
        (np.random.default_rng(0).normal(size=(10, 3)), "too few"),
        (np.full((100, 3), np.nan), "NaN"),
        (np.c_[np.random.default_rng(0).normal(size=(100, 2)), np.zeros(100)], "planar"),
    ],
)
def test_bad_clouds_raise_clear_errors(bad, msg):
    with pytest.raises(pt.CloudError, match=msg):
        pt.fit_superquadrics([bad])


def test_restricting_subfits():
    rng = np.random.default_rng(9)
    sq = random_sq(rng, "paraboloid")
    cfg = pt.FitConfig(subfits=("plain", "tapered", "bent"))
    fit = pt.fit_superquadric(_clouds([sq])[0], 0, cfg)
    assert int(fit.sq.kind) == pt.SUPERELLIPSOID
    assert not np.isfinite(float(fit.sub_scores[3]))


def _partial(cloud, rng, keep=0.6):
    """The ``keep`` fraction of points nearest a random point of the cloud (the partial
    view of benchmarks/fit_accuracy.py)."""
    c = cloud[rng.integers(len(cloud))]
    return cloud[np.argsort(np.linalg.norm(cloud - c, axis=1))[: int(keep * len(cloud))]]


def test_partial_view_preset_recovers_whole_shapes_from_one_side():
    """The defaults size an SQ to the visible points and choose by D(P,S) + D(S,P), which
    penalises the hidden side; PARTIAL_VIEW lets the scales reach beyond the data and
    chooses by D(P,S). On 60% views of plain shapes it recovers most whole shapes."""
    rng = np.random.default_rng(11)
    sqs = [random_sq(rng, "plain") for _ in range(16)]
    clouds = [_partial(c, rng) for c in _clouds(sqs)]
    err_default = _errors(sqs, pt.fit_superquadrics(clouds, 0))
    fits = pt.fit_superquadrics(clouds, 0, pt.PARTIAL_VIEW)
    err = _errors(sqs, fits)
    assert np.mean(err < 0.02) >= 0.6 and np.mean(err < 0.02) > np.mean(err_default < 0.02) + 0.3, (
        np.sort(err), np.sort(err_default))
    # the reported score is still the symmetric one, not the selection's one-sided score
    np.testing.assert_allclose(np.asarray(fits.sub_scores)[np.arange(16), np.asarray(fits.subfit)],
                               np.asarray(fits.fit_score))


def test_exact_fits_to_clean_full_views_score_at_their_sampling_floor(recovered):
    """floor_multiple: an exact fit's D(P,S) + D(S,P) is the sampling floor of its area and
    point count, about 1 for every kind, below ANY_VIEW's refit threshold."""
    for kind, (sqs, fits, err) in recovered.items():
        m = pt.floor_multiple(fits.fit_score, fits.n_points, pt.surface_areas(fits.sq))
        good = err < 0.005
        assert good.sum() >= 15 and np.all((m[good] > 0.9) & (m[good] < pt.ANY_VIEW.above)), (kind, m[good])


def test_surface_areas_of_known_shapes():
    r, h = 0.04, 0.1
    sphere = pt.Superquadric.create([r, r, r])
    cylinder = pt.Superquadric.create([r, r, h], shape=[0.05, 1.0])
    sqs = jax.tree.map(lambda *v: jnp.stack(v), sphere, cylinder)
    a = pt.surface_areas(sqs)
    np.testing.assert_allclose(a[0], 4 * np.pi * r * r, rtol=0.02)  # the coarse AREA_GRID: -1.6%
    np.testing.assert_allclose(a[1], 2 * np.pi * r * 2 * h + 2 * np.pi * r * r, rtol=0.03)


def test_any_view_refits_the_views_the_defaults_fit_badly_with_partial_view():
    """ANY_VIEW: the defaults' fit where it reaches its sampling floor (clean full views),
    its refit's (PARTIAL_VIEW with the second pass against outliers; the same keys, so the same
    fit as in a batch of its own) elsewhere."""
    rng = np.random.default_rng(11)
    sqs = [random_sq(rng, "plain") for _ in range(8)]
    full = _clouds(sqs)
    clouds = full[:4] + [_partial(c, rng) for c in full[4:]]
    auto, refitted = pt.fit_superquadrics(clouds, 0, pt.ANY_VIEW, return_refitted=True)
    default, none = pt.fit_superquadrics(clouds, 0, return_refitted=True)
    partial = pt.fit_superquadrics(clouds, 0, pt.ANY_VIEW.then)
    m = pt.floor_multiple(default.fit_score, default.n_points, pt.surface_areas(default.sq))
    redo = m > pt.ANY_VIEW.above
    assert not redo[:4].any() and redo[4:].all(), m
    assert refitted.dtype == bool and np.array_equal(refitted, redo) and not none.any()
    for a, d, p in zip(jax.tree.leaves(auto), jax.tree.leaves(default), jax.tree.leaves(partial)):
        a, d, p = np.asarray(a), np.asarray(d), np.asarray(p)
        assert a.dtype == d.dtype
        np.testing.assert_allclose(a[~redo], d[~redo], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(a[redo], p[redo], rtol=1e-6, atol=1e-9)
    assert np.mean(_errors(sqs, auto) < 0.02) > np.mean(_errors(sqs, default) < 0.02)


@pytest.mark.parametrize("kw,msg", [(dict(above=0.0), "above"), (dict(above=float("nan")), "above"),
                                    (dict(first=dict()), "FitConfig"), (dict(then=pt.FitConfig(cost="x")), "cost")])
def test_bad_fallback_is_a_clear_error(kw, msg):
    with pytest.raises(ValueError, match=msg):
        pt.fit_superquadrics([np.random.default_rng(0).normal(size=(50, 3))], 0, pt.Fallback(**kw))


def test_quadric_starts_find_the_axis_and_apex_of_a_partial_bowl():
    """An elliptic paraboloid is a quadric, so the algebraic fit behind PARTIAL_VIEW's extra
    superparaboloid starts is exact on it: from one side of a turned bowl (its PCA axes
    unrelated to the bowl's), one of the six starts opens along the true axis from the true
    apex, with the points' height above it."""
    from ptool_jax._quadric import paraboloid_starts
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    for trial in range(3):
        r, t = np.sqrt(rng.uniform(0, 1, 3000)), rng.uniform(0, 2 * np.pi, 3000)
        a = rng.uniform(0.3, 0.8, 2)
        local = np.c_[a[0] * r * np.cos(t), a[1] * r * np.sin(t), 0.9 * r * r]  # z = 0.9 ((x/a1)^2 + (y/a2)^2)
        R = Rotation.random(random_state=rng).as_matrix()
        apex = rng.uniform(-0.3, 0.3, 3)
        cloud = local @ R.T + apex
        view = _partial(cloud, rng)
        R0, t0, la = map(np.asarray, paraboloid_starts(jnp.asarray(view), jnp.ones(len(view))))
        assert R0.shape == (6, 3, 3) and t0.shape == (6, 3) and la.shape == (6, 3)
        np.testing.assert_allclose(np.linalg.det(R0), 1.0, atol=1e-9)
        best = int(np.argmax(R0[:, :, 2] @ R[:, 2]))
        assert R0[best, :, 2] @ R[:, 2] > 0.9999, trial
        np.testing.assert_allclose(t0[best], apex, atol=1e-6)
        height = np.max((view - apex) @ R[:, 2])
        assert np.exp(la[best, 2]) == pytest.approx(height, rel=1e-6)


def test_box_starts_take_an_ellipsoid_axes_from_any_view_of_it():
    """An ellipsoid is a quadric, so the eigenframe of the algebraic fit behind the tapered
    sub-fit's box starts is its own frame whatever part of it is seen; each of the three starts
    puts another axis on local z (right-handed), and on the whole ellipsoid the boxes are its
    centre and half-axes."""
    from ptool_jax._quadric import box_starts
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(8)
    for trial in range(3):
        a = np.sort(rng.uniform(0.2, 0.9, 3))
        d = rng.normal(size=(4000, 3))
        local = a * d / np.linalg.norm(d, axis=1, keepdims=True)
        R = Rotation.random(random_state=rng).as_matrix()
        centre = rng.uniform(-0.2, 0.2, 3)
        cloud = local @ R.T + centre
        for whole, view in ((True, cloud), (False, _partial(cloud, rng))):
            R0, t0, la = map(np.asarray, box_starts(jnp.asarray(view), jnp.ones(len(view))))
            assert R0.shape == (3, 3, 3) and t0.shape == (3, 3) and la.shape == (3, 3)
            np.testing.assert_allclose(np.linalg.det(R0), 1.0, atol=1e-9)
            on_z = np.argmax(np.abs(R0[:, :, 2] @ R), axis=1)  # the true axis each start puts on z
            assert sorted(on_z) == [0, 1, 2], (trial, on_z)
            np.testing.assert_allclose(np.abs(R0[:, :, 2] @ R).max(axis=1), 1.0, atol=1e-6)
            if whole:
                np.testing.assert_allclose(t0, np.broadcast_to(centre, (3, 3)), atol=0.01)
                for k in range(3):
                    np.testing.assert_allclose(np.sort(np.exp(la[k])), a, rtol=0.02)


def test_partial_view_tapered_shapes_start_from_the_quadric_frame_too():
    """Under FitConfig.multistart the tapered sub-fit also starts from boxes in the eigenframe
    of a quadric fitted to the points and from their coarse plain fits: a one-sided view's PCA
    axes can be far from a tapered shape's (benchmarks/fit_accuracy.py, 50 partial views: 0.86
    -> 0.94; a fresh draw 0.90 -> 0.92). On these 24 views 24 are recovered, 22 by the code
    before (measured)."""
    rng = np.random.default_rng(37)
    sqs = [random_sq(rng, "tapered") for _ in range(24)]
    clouds = [_partial(c, rng) for c in _clouds(sqs)]
    err = _errors(sqs, pt.fit_superquadrics(clouds, 0, pt.PARTIAL_VIEW))
    assert np.sum(err < 0.02) >= 23, np.sort(err)


@pytest.mark.parametrize("config", ["defaults_with_profile", "partial_view"])
def test_noisy_bowls_are_fitted_without_the_sampson_distance_bias(config):
    """Under noise the Sampson distance F / |grad F| draws superparaboloid fits towards a cone
    (e1 at its bound 2 on 6 of the 9 failed noisy bowls of benchmarks/fit_accuracy.py's
    PARTIAL_VIEW row); FitConfig.paraboloid_distance="profile" (on in PARTIAL_VIEW) fits each
    point's distance to the profile in its vertical half-plane instead (50 bowls with noise of
    +-5% of a1: PARTIAL_VIEW 0.82 -> 0.96, the defaults 0.84 -> 0.98). On these 12 noisy bowls
    both recover 12 and the fitted e1 is 0.014-0.015 too high on average; with the Sampson
    distance 9 and +0.072 (PARTIAL_VIEW), 8 and +0.17 (the defaults; measured)."""
    cfg = pt.PARTIAL_VIEW if config == "partial_view" else pt.FitConfig(paraboloid_distance="profile")
    rng = np.random.default_rng(2)
    sqs = [random_sq(rng, "paraboloid") for _ in range(12)]
    clouds = [c + 0.05 * float(sq.scale[0]) * rng.uniform(-1, 1, c.shape) for c, sq in zip(_clouds(sqs), sqs)]
    true_e1 = np.array([float(sq.shape[0]) for sq in sqs])
    fits = pt.fit_superquadrics(clouds, 0, cfg)
    err = _errors(sqs, fits)
    assert np.sum(err < 0.02) >= 11, np.sort(err)
    e1_bias = np.mean(np.asarray(fits.sub_sqs.shape[:, 3, 0]) - true_e1)
    assert abs(e1_bias) < 0.04, e1_bias
    if config != "partial_view":  # the defaults' Sampson distance on the same clouds
        sampson = pt.fit_superquadrics(clouds, 0, pt.FitConfig())
        assert np.mean(np.asarray(sampson.sub_sqs.shape[:, 3, 0]) - true_e1) > 0.1


def test_partial_view_multistart_recovers_bowls_tapered_and_bent_shapes_from_one_side():
    """FitConfig.multistart (on in PARTIAL_VIEW): the superparaboloid also starts along a quadric
    fit's axes and from its e2 dual, the tapered sub-fit from every coarse start's axes, the
    bent one from four starts. On 60% views the PCA starts alone end in local minima
    (benchmarks/fit_accuracy.py, 50 each: paraboloid 0.54 -> 0.92, tapered 0.74 -> 0.88, bent
    0.74 -> 0.96 with RADIUS_SLACK 2). On these 12 + 12 + 12 views 10, 11 and 11 are recovered;
    5, 9 and 10 without multistart; 9, 9 and 6 before the bent starts, RADIUS_SLACK = 2 and the
    selection's cap (measured)."""
    rng = np.random.default_rng(23)
    for kind, least in (("paraboloid", 9), ("tapered", 10), ("bent", 10)):
        sqs = [random_sq(rng, kind) for _ in range(12)]
        clouds = [_partial(c, rng) for c in _clouds(sqs)]
        err = _errors(sqs, pt.fit_superquadrics(clouds, 0, pt.PARTIAL_VIEW))
        assert np.sum(err < 0.02) >= least, (kind, np.sort(err))


def test_partial_view_chooses_bowls_over_shapes_grown_through_outliers():
    """PARTIAL_VIEW chooses by D(P,S) alone, and 20% outliers around a bowl's centre are dense
    enough to pass the sparse-point filter: a closed superellipsoid grown through them came
    nearer to them than the exact superparaboloid. Each point's distance is now capped at
    SELECT_TRUNCATION of the cloud's RMS radius (benchmarks/fit_accuracy.py: 0.72 -> 0.90). On
    these 12 clouds all 12 are recovered, 10 by the code before the cap (and before
    RADIUS_SLACK = 2 and the bent starts; measured; seeds 23 and 7: 12 and 12 against 11 and 11)."""
    rng = np.random.default_rng(5)
    sqs = [random_sq(rng, "paraboloid") for _ in range(12)]
    clouds = []
    for c, sq in zip(_clouds(sqs), sqs):
        out = rng.normal(0.0, float(np.max(sq.scale)), (len(c) // 4, 3)) + np.asarray(sq.centre)
        clouds.append(np.concatenate([c, out])[rng.permutation(len(c) + len(out))])
    err = _errors(sqs, pt.fit_superquadrics(clouds, 0, pt.PARTIAL_VIEW))
    assert np.sum(err < 0.02) >= 11, np.sort(err)


def test_bend_starts_turn_the_bending_plane_and_keep_it_for_the_cross_section_flip():
    """The four bent starts of FitConfig.multistart: the first is the start itself; turned 90
    degrees about z with a1, a2 swapped, an unbent SQ is the same surface and a bent one bends
    along its former y axis; the flip in place keeps the frame and the bending with e2 -> 2 - e2."""
    from ptool_jax._fit import _bend_starts, _to_sq

    eye, zero, one = jnp.eye(3), jnp.zeros(3), jnp.asarray(1.0)
    x = jnp.zeros(14).at[0:3].set(jnp.log(jnp.array([0.2, 0.4, 1.0]))).at[3:5].set(jnp.array([0.8, 0.4]))

    def surface(x, R):
        return np.asarray(pt.sample_surface(_to_sq(x, R, 0, eye, zero, one), jax.random.key(0), 2000).points)

    xs, Rs = _bend_starts(x, eye)
    np.testing.assert_array_equal(np.asarray(xs[0]), np.asarray(x))
    sq, turned = _to_sq(x, eye, 0, eye, zero, one), _to_sq(xs[1], Rs[1], 0, eye, zero, one)
    assert surface_chamfer(sq, turned) < 5e-4
    np.testing.assert_array_equal(np.asarray(Rs[3]), np.eye(3))
    assert float(xs[3][4]) == pytest.approx(1.6) and float(xs[3][0]) == pytest.approx(float(xs[3][1]))
    xb = x.at[13].set(0.8)
    xs, Rs = _bend_starts(xb, eye)
    for k, lateral in ((0, 0), (1, 1), (3, 0)):  # the bent axis's sag is along x, y, x
        p = surface(xs[k], Rs[k])
        sag = np.abs(np.mean(p[:, :2], axis=0))
        assert sag[lateral] > 0.05 > 0.01 > sag[1 - lateral], (k, sag)


@pytest.mark.parametrize("field,value", [("cost", "Solina"), ("paraboloid_distance", "radial"), ("extent", "box"),
                                         ("select", "one-sided"),
                                         ("subfits", ("tapered",)), ("subfits", ("plain", "cone")),
                                         ("refit_beyond", -1.0), ("refit_beyond", float("nan")),
                                         ("draws", 0), ("draws", 1.5), ("draws", True)])
def test_bad_fit_config_is_a_clear_error(field, value):
    with pytest.raises(ValueError, match=field):
        pt.fit_superquadrics([np.random.default_rng(0).normal(size=(100, 3))], 0, pt.FitConfig(**{field: value}))


def test_draws_give_each_sub_fit_its_best_slot_over_all_draws():
    """FitConfig.draws: the solver's slots (4 sub-fits, then multistart's candidates) come once
    per draw, and each sub-fit is its slot with the lowest score on the inliers over all draws
    and candidates; the sub-fit chosen among them, and the scores reported, follow from those."""
    config = pt.PARTIAL_VIEW._replace(draws=3)
    per_draw = len(F._slot_variants(config, all_draws=False))
    assert per_draw == 6 and F._slot_variants(config) == F._slot_variants(config, all_draws=False) * 3
    n = 3 * per_draw
    rng = np.random.default_rng(4)
    sqs = jax.tree.map(lambda *v: jnp.stack(v), *[pt.Superquadric.create(scale=(i, i, i), shape=(1.0, 1.0))
                                                   for i in range(1, n + 1)])  # slot i: scale i + 1
    inlier, score = rng.uniform(1, 2, n), rng.uniform(1, 2, n)
    out = F._select(jnp.ones(100), sqs, jnp.asarray(score), jnp.asarray(inlier), config)
    sub_of = np.tile([0, 1, 2, 3, 3, 3], 3)  # multistart's two candidates are superparaboloids
    best = [np.flatnonzero(sub_of == j)[np.argmin(inlier[sub_of == j])] for j in range(4)]
    np.testing.assert_array_equal(np.asarray(out.sub_sqs.scale[:, 0]), np.asarray(best) + 1.0)
    np.testing.assert_array_equal(np.asarray(out.sub_scores), score[best])
    one = F._select(jnp.ones(100), jax.tree.map(lambda v: v[np.asarray(best)], sqs), jnp.asarray(score[best]),
                    jnp.asarray(inlier[best]), pt.PARTIAL_VIEW._replace(multistart=False))
    assert int(out.subfit) == int(one.subfit) and float(out.fit_score) == float(one.fit_score)


@pytest.mark.parametrize("inlier,score,chosen", [
    ((1.0, 1.02, 1.1, 1.025), (1.0, 0.9, 0.1, 0.5), 3),  # 3 fits the points as well, far less surface away
    ((1.0, 1.02, 1.1, 1.01), (1.0, 0.9, 0.1, 0.8), 0),  # less surface away, but not by SURFACE_MARGIN
    ((1.0, 1.02, 1.1, 1.04), (1.0, 0.9, 0.1, 0.1), 0),  # far less surface, but the points fitted worse
    ((1.01, 1.02, 1.0, 1.5), (0.9, 1.0, 1.0, 0.1), 2),  # near-ties keep the lowest D(P,S), not the simplest
])
def test_points_select_takes_far_less_surface_among_equal_fits_of_the_points(inlier, score, chosen):
    """select="points": the sub-fit with the lowest D(P,S) on the inliers, unless one within
    POINTS_WITHIN of it has a D(P,S) + D(S,P) lower by SURFACE_MARGIN (a closed shape through a
    noisy bowl's points fits them as well as the bowl, with a lid far from every point)."""
    assert (F.POINTS_WITHIN, F.SURFACE_MARGIN) == (0.03, 0.25)  # the cases above sit on either side
    sqs = jax.tree.map(lambda *v: jnp.stack(v), *[pt.Superquadric.create(scale=(i, i, i), shape=(1.0, 1.0))
                                                   for i in range(1, 5)])
    config = pt.PARTIAL_VIEW._replace(multistart=False)
    out = F._select(jnp.ones(100), sqs, jnp.asarray(score), jnp.asarray(inlier), config)
    assert int(out.subfit) == chosen and float(out.sq.scale[0]) == chosen + 1.0
    assert float(out.fit_score) == score[chosen]


def test_noisy_bowls_are_not_taken_for_closed_shapes_through_their_points():
    """A closed superellipsoid through a noisy bowl's points can fit them a little better than
    the bowl (D(P,S) lower by 0.2-1.3% on fit_accuracy's clouds), with a lid far from every point.
    ANY_VIEW's refit (select="points") takes the bowl when its D(P,S) is within POINTS_WITHIN and
    its D(P,S) + D(S,P) at least SURFACE_MARGIN lower (68-91% lower there): in 16 sets of 12 bowls
    with noise of +-5% of a1 (this recipe, rng seeds 0-15) the rule before (D(P,S) within 1%, then
    the lowest D(P,S) + D(S,P)) recovered 186 and this one 188, losing none; here (seed 14) 11 and
    12 (measured)."""
    rng = np.random.default_rng(14)
    sqs = [random_sq(rng, "paraboloid") for _ in range(12)]
    clouds = [c + 0.05 * float(sq.scale[0]) * rng.uniform(-1, 1, c.shape) for c, sq in zip(_clouds(sqs), sqs)]
    fits = pt.fit_superquadrics(clouds, 0, pt.ANY_VIEW.then)
    err = _errors(sqs, fits)
    assert np.all(err < 0.02) and np.all(np.asarray(fits.subfit) == 3), (np.sort(err), fits.subfit)


@pytest.mark.parametrize("e2", [0.1, 0.3, 1.7])
def test_e2_dual_start_is_the_similar_shape_of_the_other_basin(e2):
    """The similarity start of FitConfig.similarity: e2 -> 2 - e2 turned 45 degrees about z
    is nearly the same surface (a square and a diamond), unlike the unturned 2 - e2; twice
    it is the same SQ (turned 90 degrees, a1 = a2)."""
    from ptool_jax._fit import _e2_dual, _to_sq

    eye, zero, one = jnp.eye(3), jnp.zeros(3), jnp.asarray(1.0)
    x = jnp.zeros(14).at[0:3].set(jnp.log(jnp.array([0.5, 0.5, 1.0]))).at[3:5].set(jnp.array([0.8, e2]))
    sq = _to_sq(x, eye, 0, eye, zero, one)
    xd, Rd = _e2_dual(x, eye)
    dual = _to_sq(xd, Rd, 0, eye, zero, one)
    assert float(dual.shape[1]) == pytest.approx(2.0 - e2)
    unturned = _to_sq(x.at[4].set(2.0 - e2), eye, 0, eye, zero, one)
    assert surface_chamfer(sq, dual) < 0.02 < 0.15 < surface_chamfer(sq, unturned)
    assert surface_chamfer(sq, _to_sq(*_e2_dual(xd, Rd), 0, eye, zero, one)) < 5e-4


def test_distance_to_sample_planes_has_no_sampling_floor():
    """PARTIAL_VIEW chooses its sub-fit by each point's distance to the tangent plane of its
    nearest surface sample. Points on the surface are far nearer to it than to the nearest
    sample (that floor, ~half the sample spacing, hid wrong fits of partial views); a point
    3 mm out along the normal is 3 mm away; a far point is within a patch radius of its
    nearest-sample distance (an open rim's plane does not extend). The sampler's area is the
    surface's (a sphere's 4 pi r^2)."""
    from ptool_jax._fit import PATCH_RADIUS, SCORE_GRID, _to_sample_planes
    from ptool_jax._nearest import pairwise_sq as _pairwise_sq
    from ptool_jax._sampling import _sample_points_normals

    r = 0.04
    sphere = pt.Superquadric.create(scale=(r, r, r), shape=(1.0, 1.0))
    _, _, area = _sample_points_normals(sphere, jax.random.key(0), 1000, SCORE_GRID, "plain")
    assert float(area) == pytest.approx(4 * np.pi * r * r, rel=0.01)
    for kind, variant in (("bent", "bent"), ("tapered", "tapered"), ("paraboloid", "paraboloid")):
        sq = random_sq(np.random.default_rng(3), kind)
        S, N, area = _sample_points_normals(sq, jax.random.key(0), 1000, SCORE_GRID, variant)
        h = jnp.sqrt(area / 1000)
        on = pt.sample_surface(sq, jax.random.key(1), 2000)

        def both(P):
            d2 = _pairwise_sq(P, S)
            return (np.asarray(jnp.sqrt(jnp.min(d2, axis=1))),
                    np.asarray(_to_sample_planes(P, jnp.argmin(d2, axis=1), S, N, h)))

        nn, d = both(on.points)
        assert np.mean(d) < 0.2 * np.mean(nn), (kind, np.mean(d), np.mean(nn))
        nn_out, d_out = both(on.points + 0.003 * on.normals)
        assert np.median(np.abs(d_out - 0.003)) < 1e-4, kind
        nn_far, d_far = both(on.points[:100] + 0.2 * on.normals[:100])
        assert np.all(d_far <= nn_far + 1e-9) and np.all(d_far >= nn_far - PATCH_RADIUS * float(h) - 1e-9), kind


def test_paraboloid_rim_is_set_by_points_on_its_surface_only():
    """The superparaboloid's rim goes to the highest cloud point on its surface: up past
    the solver's rim to surface points above it, not up to outliers over the bowl (which
    survived the sparse-point filter in 20%-outlier clouds and used to lift the rim to
    themselves: paraboloid success 0.48 -> 0.84 on benchmarks/fit_accuracy.py's d_outlier)."""
    from ptool_jax._fit import _truncate_rim

    rng = np.random.default_rng(0)
    r, t = np.sqrt(rng.uniform(0, 0.2, 400)), rng.uniform(0, 2 * np.pi, 400)
    bowl = np.c_[r * np.cos(t), r * np.sin(t), 4 * r * r]  # z = a3 ((x/a1)^2 + (y/a2)^2), a = (0.5, 0.5, 1), up to z 0.8
    above = np.array([0.0, 0.0, 1.5]) + 0.01 * rng.normal(size=(40, 3))  # a dense clump over the bowl
    q = jnp.asarray(np.concatenate([bowl, above]))
    w = jnp.ones(len(q))
    a = np.array([0.5, 0.5, 1.0]) * np.array([0.6 ** 0.5, 0.6 ** 0.5, 0.6])  # the same surface, rim at z 0.6
    x = jnp.zeros(14).at[0:3].set(jnp.log(jnp.asarray(a))).at[3:5].set(1.0)
    la = np.asarray(_truncate_rim(x, jnp.eye(3), q.T, w)[0:3])  # points coordinate-major (3, M)
    assert np.exp(la[2]) == pytest.approx(bowl[:, 2].max(), rel=1e-6)  # the rim: the bowl's top, not the clump
    # the surface is unchanged: a1 = 0.5 a3^(e1/2) with e1 = 1
    np.testing.assert_allclose(np.exp(la[:2]), 0.5 * np.exp(la[2]) ** 0.5, rtol=1e-6)


def test_paraboloid_rim_of_a_noisy_bowl_is_not_raised_by_the_noise():
    """With uniform noise of +-d per coordinate the highest point on the surface lies about d
    above the true rim; the rim is set RIM_NOISE robust spreads below it, so it lands within
    a third of d of the truth (and exactly at the top on a clean bowl, the test above)."""
    from ptool_jax._fit import _truncate_rim

    rng = np.random.default_rng(1)
    r, t = np.sqrt(rng.uniform(0, 0.2, 2000)), rng.uniform(0, 2 * np.pi, 2000)
    d = 0.03
    bowl = np.c_[r * np.cos(t), r * np.sin(t), 4 * r * r] + rng.uniform(-d, d, (2000, 3))  # true rim at z 0.8
    x = jnp.zeros(14).at[0:3].set(jnp.log(jnp.asarray([0.5, 0.5, 1.0]))).at[3:5].set(1.0)
    rim = float(np.exp(_truncate_rim(x, jnp.eye(3), jnp.asarray(bowl.T), jnp.ones(len(bowl)))[2]))
    assert bowl[:, 2].max() > 0.8 + 0.6 * d  # the noise does overshoot
    assert abs(rim - 0.8) < d / 3, rim


def test_second_pass_sets_aside_a_dense_cluster_off_the_surface_and_neither_surface_nor_noise():
    """FitConfig.refit_beyond (_set_aside), with the true shape as the first fit: a cluster of
    points off the surface, dense enough to pass the sparse-point filter (as 20% outliers around a
    cloud's centre are), is set aside; no surface point is, clean or with noise of +-5% of the
    largest scale (at least the fit_accuracy protocol's)."""
    rng = np.random.default_rng(12)
    config = pt.ANY_VIEW.then
    assert config.refit_beyond > 0
    aside = jax.jit(lambda p, sq: F._set_aside(p, jnp.ones(len(p)), F._inliers(p, jnp.ones(len(p)), config), sq,
                                               jax.random.key(3), config))
    for kind in ("plain", "tapered", "bent", "paraboloid"):
        sqs = [random_sq(rng, kind) for _ in range(3)]
        for sq, clean, noisy in zip(sqs, _clouds(sqs), _clouds(sqs, noise=0.05, seed=1)):
            a = float(np.max(sq.scale))
            s = pt.sample_surface(sq, jax.random.key(5), 1)
            lump = np.asarray(s.points[0] + 0.3 * a * s.normals[0]) + 0.01 * a * rng.normal(size=(60, 3))
            P = np.concatenate([clean, lump])
            assert np.all(np.asarray(F._inliers(P, np.ones(len(P)), config))[-60:] > 0)  # the filter keeps it
            keep, any_aside = aside(P, sq)
            assert bool(any_aside) and np.all(np.asarray(keep)[-60:] == 0), kind
            assert np.all(np.asarray(keep)[:-60] == 1), (kind, np.flatnonzero(np.asarray(keep)[:-60] == 0))
            for cloud in (clean, noisy):
                keep, any_aside = aside(cloud, sq)
                assert not bool(any_aside) and np.all(np.asarray(keep) == 1), kind


def test_second_pass_recovers_shapes_a_dense_lump_of_outliers_pulled_away():
    """PARTIAL_VIEW and refit_beyond (ANY_VIEW's refit with one draw, as measured): 150 points in
    a tight lump (sd 3% of the largest scale) 0.4 of it off each bowl's surface pass the sparse-point filter and pull
    PARTIAL_VIEW's fit (2 of these 12 recovered, measured); fitted again without the points far
    from that fit, 9 are; no fit that was right turns wrong, and a cloud with nothing to set aside
    keeps its fit exactly."""
    rng = np.random.default_rng(3)
    sqs = [random_sq(rng, "paraboloid") for _ in range(12)]
    clouds = []
    for c, sq in zip(_clouds(sqs), sqs):
        a = float(np.max(sq.scale))
        s = pt.sample_surface(sq, jax.random.key(int(rng.integers(1000))), 1)
        lump = np.asarray(s.points[0] + 0.4 * a * s.normals[0]) + 0.03 * a * rng.normal(size=(150, 3))
        clouds.append(np.concatenate([c, lump]))
    clean = _clouds(sqs[:1])
    first = pt.fit_superquadrics(clouds + clean, 0, pt.PARTIAL_VIEW)
    second = pt.fit_superquadrics(clouds + clean, 0, pt.ANY_VIEW.then._replace(draws=1))
    e0, e1 = _errors(sqs, first)[:12], _errors(sqs, second)[:12]
    assert np.sum(e1 < 0.02) >= 8 and np.sum(e0 < 0.02) <= 4, (np.round(e0, 3), np.round(e1, 3))
    assert np.all(e1[e0 < 0.02] < 0.02)
    for a, b in zip(jax.tree.leaves(first), jax.tree.leaves(second)):
        np.testing.assert_array_equal(np.asarray(a)[12], np.asarray(b)[12])


def test_two_draws_recover_partial_views_that_one_draw_misses():
    """FitConfig.draws (2 in ANY_VIEW's refit): a fit depends on which points its LM sees, and the
    best of two draws by the inlier score recovered 163 of 168 tapered 60% views (14 sets of 12)
    where one draw recovered 158, losing none (measured); in this set one draw misses 2 of the 12
    and two draws none. Draw 0 is the one-draw run, but the better draw by the inlier score need
    not be the better by the truth, so keeping one draw's recoveries is measured here, not given."""
    rng = np.random.default_rng(6)
    sqs = [random_sq(rng, "tapered") for _ in range(12)]
    clouds = [_partial(c, rng) for c in _clouds(sqs)]
    assert pt.ANY_VIEW.then.draws == 2
    one = _errors(sqs, pt.fit_superquadrics(clouds, 0, pt.ANY_VIEW.then._replace(draws=1))) < 0.02
    two = _errors(sqs, pt.fit_superquadrics(clouds, 0, pt.ANY_VIEW.then)) < 0.02
    assert np.all(two[one]) and two.sum() >= one.sum() + 2, (one, two)
