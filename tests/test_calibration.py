"""Threshold calibration: known answers, and the shipped calibration file."""

import json

import numpy as np
import pytest

from sims_mjx import TASK_NAMES
from sims_mjx._calibration import CALIBRATION_FILE, best_per_tool, fit_thresholds, thresholds
from sims_mjx._simulate import categorize


def test_separable_outputs_are_recovered_exactly():
    rng = np.random.default_rng(0)
    target = rng.integers(1, 5, 80)
    best = target + rng.uniform(-0.4, 0.4, 80)  # category c lives in (c - 0.4, c + 0.4)
    thr, acc = fit_thresholds(best, target)
    assert acc == 1.0 and thr[0] < thr[1] < thr[2]
    assert np.array_equal(categorize(best, thr), target)
    # ties go to the widest margins: thresholds sit between the categories' clouds
    np.testing.assert_allclose(thr, [1.5, 2.5, 3.5], atol=0.25)


def test_noisy_outputs_beat_a_constant_guess_and_nan_is_ignored():
    rng = np.random.default_rng(1)
    target = rng.integers(1, 5, 200)
    best = target + rng.normal(0, 0.6, 200)
    best[:5] = np.nan
    _, acc = fit_thresholds(best, target)
    assert acc > max(np.mean(target[5:] == c) for c in range(1, 5)) + 0.2


def test_balanced_objective_keeps_a_rare_category_that_accuracy_gives_up():
    # 90 tools of category 1 overlapping 10 of category 4: accuracy alone is best served by
    # calling (almost) everything 1; the balanced objective must still find the 4s
    rng = np.random.default_rng(2)
    target = np.r_[np.ones(90, int), np.full(10, 4)]
    best = np.r_[rng.normal(0.0, 1.0, 90), rng.normal(2.0, 1.0, 10)]
    thr_a, acc = fit_thresholds(best, target)
    thr_b, bal = fit_thresholds(best, target, objective="balanced")
    rec4 = lambda thr: np.mean(categorize(best[90:], thr) == 4)  # noqa: E731
    rec1 = lambda thr: np.mean(categorize(best[:90], thr) == 1)  # noqa: E731
    assert rec4(thr_b) > rec4(thr_a) and rec4(thr_b) >= 0.6
    assert bal == pytest.approx((rec1(thr_b) + rec4(thr_b)) / 2)
    assert acc >= np.mean(categorize(best, thr_b) == target)  # each objective is optimal for itself
    with pytest.raises(ValueError, match="objective"):
        fit_thresholds(best, target, objective="f1")


def test_metric1_objective_hedges_where_the_outputs_do_not_tell_1_from_4():
    # half the tools 1, half 4, outputs unrelated to them: calling a tool 1 or 4 risks a
    # 1-for-4 swap (Metric 1 term 0), a 2 or a 3 costs at most 4/9, so the Metric-1-optimal
    # thresholds call most tools 2 or 3 (a constant 2 scores 0.722) and accuracy's do not
    from project._metrics import metric1

    rng = np.random.default_rng(3)
    target = np.r_[np.ones(60, int), np.full(60, 4)]
    best = rng.uniform(0, 1, 120)
    thr_m, m1 = fit_thresholds(best, target, objective="metric1")
    thr_a, _ = fit_thresholds(best, target)
    pm, pa = categorize(best, thr_m), categorize(best, thr_a)
    assert m1 == pytest.approx(metric1(pm, target)) and m1 >= 1 - (1 + 4) / 9 / 2
    assert metric1(pa, target) < m1 and np.mean((pm == 2) | (pm == 3)) > 0.5 > np.mean((pa == 2) | (pa == 3))
    # separable outputs of all four categories: Metric 1 recovers them too
    target = rng.integers(1, 5, 80)
    thr, m1 = fit_thresholds(target + rng.uniform(-0.4, 0.4, 80), target, objective="metric1")
    assert m1 == 1.0
    np.testing.assert_allclose(thr, [1.5, 2.5, 3.5], atol=0.25)


def test_best_per_tool_takes_the_max_and_skips_failures():
    out = np.array([0.1, np.nan, 0.5, np.nan, np.nan])
    tool = np.array([0, 0, 0, 1, 2])
    best = best_per_tool(out, tool, 3)
    assert best[0] == 0.5 and np.isnan(best[1]) and np.isnan(best[2])


def test_shipped_calibration_is_valid():
    if not CALIBRATION_FILE.is_file():
        pytest.skip("no calibration file")
    cal = json.loads(CALIBRATION_FILE.read_text())
    assert cal["version"] >= 1
    for task, entry in cal["tasks"].items():
        assert task in TASK_NAMES
        t = entry["thresholds"]
        assert len(t) == 3 and t[0] < t[1] < t[2] and 0 <= entry["accuracy"] <= 1
        assert thresholds(task) == tuple(t)
