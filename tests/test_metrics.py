"""Evaluation metrics: known answers and Monte Carlo checks of the baselines."""

import numpy as np
import pytest

from project import _metrics as M


def test_known_answers():
    true = np.array([1, 2, 3, 4])
    assert M.metric1(true, true) == 1.0
    assert M.metric1(np.full(4, 2), true) == pytest.approx(np.mean([1 - 1 / 9, 1, 1 - 1 / 9, 1 - 4 / 9]))
    assert M.metric1(np.array([4, 4, 1, 1]), np.array([1, 1, 4, 4])) == 0.0
    assert M.accuracy(np.array([1, 2, 2, 4]), true) == 0.75
    assert M.balanced_accuracy(np.full(4, 3), true) == 0.25
    assert M.balanced_accuracy(np.array([2, 2, 3]), np.array([2, 2, 3])) == 1.0
    cm = M.confusion_matrix(np.array([1, 1, 3, 4]), true)
    assert cm.sum() == 4 and cm[1, 0] == 1 and np.trace(cm) == 3
    assert M.per_category_accuracy(np.array([2, 2]), np.array([2, 3]))[1] is None
    assert M.selection_hit([0.1, 0.9, 0.5], [1, 4, 4]) and not M.selection_hit([0.9, 0.1, 0.5], [1, 4, 4])
    assert M.spearman([1, 2, 3, 4], true) == pytest.approx(1.0)
    assert M.spearman([1, 1, 1, 1], true) is None


def test_random_baseline_matches_its_expectation():
    true = np.array([1, 2, 2, 3, 4, 2, 3])
    b = M.random_baseline(true, draws=100_000, seed=3)
    # E[(r - g)^2] for r uniform on 1..4 is 1.25 + (2.5 - g)^2
    expect = np.mean(1 - (1.25 + (2.5 - true) ** 2) / 9)
    assert b["mean"] == pytest.approx(expect, abs=2e-3)
    assert b["p05"] > b["mean"] + b["sd"]


def test_constant_baselines():
    true = np.array([2, 2, 2, 3])
    c = M.constant_baselines(true)
    assert c[2]["accuracy"] == 0.75 and c[2]["balanced_accuracy"] == 0.5
    assert max(v["metric1"] for v in c.values()) == c[2]["metric1"]


def test_bad_categories_are_rejected():
    with pytest.raises(ValueError, match="categories"):
        M.metric1([0, 2], [1, 2])
    with pytest.raises(ValueError, match="1-D"):
        M.accuracy([], [])
