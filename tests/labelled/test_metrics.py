"""Evaluation metrics and the e90 baseline against hand-computed cases."""

import numpy as np
import pytest

from siwnet.labelled import metrics
from siwnet.runtime import truncnorm


def test_e90_baseline_hand_computed():
    # |errors| = 0.0, 0.1, ..., 0.9: the 90th percentile (linear interpolation) is 0.81.
    target = np.zeros(10)
    friction = np.arange(10) / 10
    assert metrics.e90_half_width(target, friction) == pytest.approx(0.81)
    lower, upper = metrics.e90_interval(np.array([0.05, 0.5, 0.97]), 0.1)
    np.testing.assert_allclose(lower, [0.0, 0.4, 0.87])
    np.testing.assert_allclose(upper, [0.15, 0.6, 1.0])


def test_scores_hand_computed():
    target = np.array([0.2, 0.5, 0.9])
    friction = np.array([0.3, 0.5, 0.6])
    lower = np.array([0.1, 0.4, 0.5])
    upper = np.array([0.4, 0.6, 0.7])
    s = metrics.score(target, friction, lower, upper, 0.9)
    assert s.mae == pytest.approx((0.1 + 0 + 0.3) / 3)
    assert s.rmse == pytest.approx(np.sqrt((0.01 + 0 + 0.09) / 3))
    assert s.coverage == pytest.approx(2 / 3)
    assert s.width == pytest.approx((0.3 + 0.2 + 0.2) / 3)
    # The third target misses the upper bound by 0.2: 0.2 + 20 * 0.2.
    assert s.interval_score == pytest.approx((0.3 + 0.2 + 0.2 + 20 * 0.2) / 3)
    assert s.crps is None
    with_sigma = metrics.score(target, friction, lower, upper, 0.9, sigma=np.full(3, 0.1))
    assert with_sigma.crps == pytest.approx(np.mean(truncnorm.crps(target, friction, np.full(3, 0.1))))
