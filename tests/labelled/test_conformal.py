"""Split-conformal sigma scale: each frame's covering scale, the rank, the guarantee, the refusal."""

import numpy as np
import pytest

from siwnet.labelled import metrics
from siwnet.runtime import truncnorm


def exchangeable_frames(count, seed):
    """Friction estimates with a sigma that is wrong by a varying factor, labels in [0, 1]."""
    rng = np.random.default_rng(seed)
    friction = rng.uniform(0.05, 0.95, count)
    true_sigma = rng.uniform(0.03, 0.2, count)
    target = np.clip(friction + rng.normal(0, true_sigma), 0, 1)
    sigma = true_sigma * rng.uniform(0.3, 1.2, count)  # mostly overconfident, never right
    return target, friction, sigma


def test_each_frame_is_covered_at_its_scale_and_not_below_it():
    target, friction, sigma = exchangeable_frames(300, 0)
    scales = metrics.covering_scales(target, friction, sigma, 0.9)
    assert np.all(np.isfinite(scales)) and np.all(scales > 0)
    for factor, expect in ((1.0, True), (0.98, False)):
        lower, upper = truncnorm.hdi(friction, sigma * scales * factor, 0.9)
        inside = (target >= lower) & (target <= upper)
        moved = scales > 1e-3  # frames covered at the smallest scale tried stay covered
        assert np.all(inside) if expect else not np.any(inside[moved])


def test_rank_and_the_fewest_frames_for_a_level():
    assert metrics.conformal_rank(9, 0.9) == 9 and metrics.conformal_rank(600, 0.9) == 541
    assert metrics.conformal_rank(19, 0.9) == 18  # 20 * 0.9 is exactly 18, not 18.000000000000004
    # k <= n needs n >= level / (1 - level)
    assert [metrics.conformal_set_size(level) for level in (0.5, 0.8, 0.9, 0.95, 0.99)] == [1, 4, 9, 19, 99]
    for level in (0.8, 0.9, 0.95):
        n = metrics.conformal_set_size(level)
        assert metrics.conformal_rank(n, level) <= n and metrics.conformal_rank(n - 1, level) > n - 1


def test_coverage_is_at_least_the_level_over_many_splits():
    """The guarantee: on exchangeable frames, coverage averaged over random splits is >= level
    (for continuous scores it is k / (n + 1), at most level + 1 / (n + 1))."""
    target, friction, sigma = exchangeable_frames(6000, 1)
    scores = metrics.covering_scales(target, friction, sigma, 0.9)
    rng = np.random.default_rng(2)
    for n in (9, 19, 50):
        k = metrics.conformal_rank(n, 0.9)
        covered = []
        for _ in range(800):
            order = rng.permutation(len(scores))
            scale = np.sort(scores[order[:n]])[k - 1]
            covered.append(np.mean(scores[order[n : n + 200]] <= scale))
        mean = float(np.mean(covered))
        assert k / (n + 1) - 0.01 <= mean <= k / (n + 1) + 0.01, (n, mean)
        assert mean >= 0.9 - 0.01  # Monte Carlo slack: 800 splits of 200 frames
    # The scale is what the interval uses: its coverage on the other frames matches the scores'.
    fitted = metrics.conformal_sigma_scale(target[:600], friction[:600], sigma[:600], 0.9)
    assert fitted.rank == 541 and fitted.frames == 600 and fitted.needed == 9
    rest = metrics.coverage_with_scale(target[600:], friction[600:], sigma[600:], fitted.scale, 0.9)
    assert rest == pytest.approx(np.mean(scores[600:] <= fitted.scale), abs=1e-9)
    assert 0.87 <= rest <= 0.93


def test_a_set_too_small_for_the_level_is_refused():
    target, friction, sigma = exchangeable_frames(8, 3)
    with pytest.raises(ValueError, match="8 conformal-set frames are too few for a 0.9 interval.*at least 9"):
        metrics.conformal_sigma_scale(target, friction, sigma, 0.9)
    assert metrics.conformal_sigma_scale(target, friction, sigma, 0.8).rank == 8  # ceil(9 * 0.8)
    with pytest.raises(ValueError, match="between 0 and 1"):
        metrics.conformal_set_size(1.0)
