"""Fusion along a drive: the Kalman update, resets, the interval, and coverage on a simulated drive."""

import math
from dataclasses import replace

import numpy as np
import pytest

from siwnet.runtime import truncnorm
from siwnet.runtime.estimate import Estimate
from siwnet.runtime.fusion import DriveFilter, fuse_sequence


def frame(friction, sigma, level=0.9):
    lower, upper = truncnorm.hdi(np.float64(friction), np.float64(sigma), level)
    return Estimate(friction, sigma, float(lower), float(upper), 0.09 + 0.73 * friction)


def test_two_frames_at_once_average_with_inverse_variance_weights():
    fuse = DriveFilter(window_s=5.0, process_noise=1e-3, grip_from_friction=lambda f: 0.09 + 0.73 * f)
    first = frame(0.4, 0.1)
    assert fuse.update(first, 100.0) == first and fuse.frames == 1  # nothing to fuse yet
    fused = fuse.update(frame(0.6, 0.2), 101.0)
    prior = 0.1**2 + 1e-3 * 1.0
    gain = prior / (prior + 0.2**2)
    assert fused.friction == pytest.approx(0.4 + gain * 0.2)
    assert fused.sigma == pytest.approx(math.sqrt((1 - gain) * prior)) and fused.sigma < 0.1
    lower, upper = truncnorm.hdi(np.float64(fused.friction), np.float64(fused.sigma), 0.9)
    assert (fused.lower, fused.upper) == pytest.approx(
        (float(lower), float(upper))
    ) and fused.lower < fused.friction < fused.upper
    assert fused.grip == pytest.approx(0.09 + 0.73 * fused.friction) and fuse.frames == 2


def test_the_interval_stays_in_zero_one_near_the_ends():
    fuse = DriveFilter(window_s=5.0, process_noise=1e-3)
    for t in range(6):
        fused = fuse.update(frame(0.02, 0.05), float(t))
    assert fused.lower == 0.0 and 0.0 < fused.upper < 0.1 and fused.sigma < 0.05


@pytest.mark.parametrize("gap", [30.0, -1.0])
def test_a_long_gap_or_time_running_backwards_starts_afresh(gap):
    fuse = DriveFilter(window_s=10.0)
    for t in range(5):
        fuse.update(frame(0.8, 0.1), float(t))
    after = frame(0.2, 0.1)
    assert fuse.update(after, 4.0 + gap) == after and fuse.frames == 1


def test_an_invalid_frame_passes_through_and_resets():
    fuse = DriveFilter(window_s=10.0)
    fuse.update(frame(0.5, 0.1), 0.0)
    bad = Estimate(float("nan"), 0.1, 0.3, 0.7, 0.4)
    assert fuse.update(bad, 1.0) is bad and fuse.frames == 0
    with pytest.raises(ValueError, match="positive number of seconds"):
        DriveFilter(window_s=0.0)
    with pytest.raises(ValueError, match="process noise"):
        DriveFilter(window_s=1.0, process_noise=-1.0)


def test_on_a_drifting_drive_fusion_narrows_the_interval_and_keeps_its_coverage():
    """Friction drifts as a random walk with the filter's process noise; each frame measures it
    with independent noise of its sigma. The fused interval is then the exact posterior's."""
    rng = np.random.default_rng(0)
    q, frames, drives = 0.001, 40, 150
    covered, width, frame_width, errors, frame_errors = [], [], [], [], []
    for _ in range(drives):
        times = np.cumsum(rng.uniform(1.0, 3.0, frames))
        truth = np.clip(
            rng.uniform(0.3, 0.7) + np.cumsum(rng.normal(0, np.sqrt(q * np.diff(times, prepend=times[0])))), 0.05, 0.95
        )
        sigma = rng.uniform(0.05, 0.12, frames)
        friction = np.clip(truth + rng.normal(0, sigma), 0.0, 1.0)
        fused, _, lower, upper = fuse_sequence(friction, sigma, times, window_s=10.0, process_noise=q)
        covered.append(np.mean((truth >= lower) & (truth <= upper)))
        width.append(np.mean(upper - lower))
        lo, hi = truncnorm.hdi(friction, sigma, 0.9)
        frame_width.append(np.mean(hi - lo))
        errors.append(np.mean(np.abs(fused - truth)))
        frame_errors.append(np.mean(np.abs(friction - truth)))
    assert 0.87 <= np.mean(covered) <= 0.93
    assert np.mean(width) < 0.7 * np.mean(frame_width) and np.mean(errors) < 0.75 * np.mean(frame_errors)


def test_each_wheel_track_is_fused_on_its_own_and_restarts_with_the_whole_road():
    rng = np.random.default_rng(3)
    times = [0.0, 0.5, 1.0, 1.5, 30.0, 30.5]  # a gap longer than the window before the fifth frame
    road, left, right = (list(rng.uniform(0.2, 0.9, len(times))) for _ in range(3))
    sigmas = list(rng.uniform(0.05, 0.15, len(times)))
    fuse = DriveFilter(window_s=10.0)
    fused = []
    for t, f, fl, fr, s in zip(times, road, left, right, sigmas):
        estimate = replace(frame(f, s), tracks={"left": frame(fl, s), "right": frame(fr, s)})
        fused.append(fuse.update(estimate, t))
    for name, values in (("left", left), ("right", right)):
        expected = fuse_sequence(values, sigmas, times, window_s=10.0)
        got = [[getattr(f.tracks[name], key) for f in fused] for key in ("friction", "sigma", "lower", "upper")]
        assert np.allclose(got, expected, atol=1e-12), name
    # Each track as a frame's after the restart, fused again after it; never the whole road's numbers.
    assert fused[4].tracks["left"].friction == left[4] and fused[5].tracks["left"].friction != left[5]
    assert fused[3].tracks["left"].friction != fused[3].friction
    # An invalid frame resets the tracks too: the next frame's tracks are its own.
    fuse.update(Estimate(float("nan"), 0.1, 0.3, 0.7, 0.4), 31.0)
    after = fuse.update(replace(frame(0.5, 0.1), tracks={"left": frame(0.1, 0.1)}), 31.5)
    assert after.tracks["left"].friction == 0.1 and after.friction == 0.5
