"""The corruption kinds of `siwnet robustness`: each one's pixels pinned for a seed, and what it must do to a frame."""

from __future__ import annotations

import numpy as np
import pytest

from siwnet.labelled import corruptions as C
from siwnet.labelled.corruptions import Corruption


def scene(width: int = 256, height: int = 192) -> np.ndarray:
    """A smooth, textured BGR frame made by numpy alone (the same bytes on every machine)."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    b = 90 + 60 * np.sin(x / 7.0) * np.cos(y / 11.0) + 0.2 * y
    g = 110 + 50 * np.sin((x + y) / 9.0) + 0.1 * x
    r = 120 + 70 * np.cos(x / 13.0 - y / 5.0)
    return np.clip(np.rint(np.stack([b, g, r], axis=2)), 0, 255).astype(np.uint8)


# (kind, severity): (mean |change| in levels, pixel (50, 60), pixel (150, 200)) for generator seed 7, computed once.
KNOWN = {
    ("jpeg", 60): (2.4812, [98, 102, 160], [107, 177, 86]),
    ("exposure", 0.9): (5.6499, [87, 94, 156], [107, 168, 84]),
    ("gamma", 0.9): (8.8432, [102, 109, 171], [122, 183, 98]),
    ("noise", 3): (2.3835, [90, 101, 162], [114, 176, 87]),
    ("blur", 2): (2.2819, [93, 100, 160], [112, 174, 91]),
    ("motion", 9): (2.2901, [94, 99, 158], [111, 176, 92]),
    ("shake", 2): (7.9369, [99, 115, 172], [110, 180, 78]),
    ("fog", 0.6): (54.0099, [165, 164, 186], [173, 195, 155]),
    ("low-light", 0.3): (51.8206, [48, 57, 92], [64, 101, 47]),
    ("h264", 2): (3.2695, [90, 100, 158], [113, 176, 84]),
    ("drops", 0.1): (4.4391, [118, 131, 149], [138, 171, 136]),
    ("snow", 0.1): (17.8516, [235, 235, 235], [235, 235, 235]),
}


@pytest.mark.parametrize("key", list(KNOWN), ids=[f"{k}-{s:g}" for k, s in KNOWN])
def test_known_answer_for_a_seed(key):
    kind, severity = key
    if kind == "h264" and not C.h264_available():
        pytest.skip("PyAV with libx264 is not installed (the [video] extra)")
    frame = scene()
    out = C.corrupt(frame, Corruption(kind, severity), np.random.default_rng(7))
    again = C.corrupt(frame, Corruption(kind, severity), np.random.default_rng(7))
    mean, first, second = KNOWN[key]
    assert out.shape == frame.shape and out.dtype == np.uint8
    assert np.array_equal(out, again)  # deterministic for a generator
    # A level of slack: SIMD paths of encoders and filters may round one value differently on other CPUs.
    assert np.abs(out.astype(int) - frame).mean() == pytest.approx(mean, abs=0.02)
    assert np.abs(out[50, 60].astype(int) - first).max() <= 1
    assert np.abs(out[150, 200].astype(int) - second).max() <= 1


def change(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int32) - b).mean())


def test_jpeg_changes_more_at_lower_quality():
    frame = scene()
    changes = [change(C.jpeg(frame, q), frame) for q in (95, 75, 40, 25)]
    assert changes == sorted(changes) and changes[-1] > 2 * changes[0]


def test_exposure_and_gamma_move_every_pixel_one_way():
    frame = scene()
    for darker, brighter in (
        (C.exposure(frame, 0.7), C.exposure(frame, 1.25)),
        (C.gamma(frame, 1.25), C.gamma(frame, 0.7)),
    ):
        assert np.all(darker <= frame) and np.all(brighter >= frame)
        assert change(darker, frame) > 5 and change(brighter, frame) > 5
    # Exposure is a gain on light: halving it darkens a mid grey (118) to about 86, not 59.
    grey = np.full((4, 4, 3), 118, np.uint8)
    assert 80 <= int(C.exposure(grey, 0.5)[0, 0, 0]) <= 90


def test_noise_has_its_sigma_and_other_seeds_draw_other_noise():
    frame = np.full((200, 200, 3), 128, np.uint8)
    out = C.noise(frame, 5.0, np.random.default_rng(1))
    assert float((out.astype(float) - 128).std()) == pytest.approx(5.0, rel=0.03)
    assert not np.array_equal(out, C.noise(frame, 5.0, np.random.default_rng(2)))


def sharpness(frame: np.ndarray) -> float:
    grey = frame.astype(np.float64).mean(axis=2)
    return float(np.var(np.diff(grey, axis=0)) + np.var(np.diff(grey, axis=1)))


def test_blurs_take_detail_away_with_severity():
    frame = scene()
    for kind in ("blur", "motion"):
        levels = [
            sharpness(C.corrupt(frame, Corruption(kind, s), np.random.default_rng(0))) for s in C.SEVERITIES[kind]
        ]
        assert levels == sorted(levels, reverse=True) and levels[0] < sharpness(frame)


def test_shake_shifts_the_picture():
    frame = scene()
    out = C.shake(frame, 3.0, 0.0)  # 3 px to the right
    assert np.array_equal(out[:, 10:-10], frame[:, 7:-13])


def test_fog_takes_contrast_toward_the_airlight():
    frame = scene()
    out = C.fog(frame, 0.6)
    assert float(out.std()) == pytest.approx(0.4 * float(frame.std()), rel=0.02)
    airlight = np.array(C.AIRLIGHT_BGR)
    assert np.abs(out.reshape(-1, 3).mean(0) - airlight).max() < np.abs(frame.reshape(-1, 3).mean(0) - airlight).max()


def test_low_light_darkens_and_adds_more_noise_the_darker_it_is():
    frame = np.full((100, 100, 3), 128, np.uint8)
    dim, dimmer = (C.corrupt(frame, Corruption("low-light", g), np.random.default_rng(0)) for g in (0.5, 0.15))
    assert dimmer.mean() < dim.mean() < 128
    assert dimmer.std() > dim.std() > 1.5


def test_h264_loses_more_at_the_lower_bitrate():
    if not C.h264_available():
        pytest.skip("PyAV with libx264 is not installed (the [video] extra)")
    frame = scene(640, 352)
    assert change(C.h264(frame, 0.5), frame) > change(C.h264(frame, 8.0), frame) > 0


@pytest.mark.parametrize("kind", ["drops", "snow"])
def test_glass_covers_about_its_share(kind):
    frame = scene(640, 480)
    for share in (0.03, 0.1, 0.25):
        out = C.corrupt(frame, Corruption(kind, share), np.random.default_rng(3))
        covered = float(np.mean(np.abs(out.astype(int) - frame).max(axis=2) > (20 if kind == "snow" else 2)))
        assert 0.4 * share < covered < 2.0 * share, (share, covered)


def test_a_crop_on_the_block_grid_gets_the_full_frames_pixels():
    """What the training side relies on: a crop at `origin` changes as the same part of the full frame does."""
    frame = scene(480, 320)
    y0, x0, y1, x1 = 64, 96, 256, 400
    for corruption in (
        Corruption("jpeg", 40),
        Corruption("exposure", 0.8),
        Corruption("fog", 0.4),
        Corruption("snow", 0.1),
        Corruption("blur", 2),
    ):
        full = C.corrupt(frame, corruption, np.random.default_rng(5))
        crop = C.corrupt(
            frame[y0:y1, x0:x1], corruption, np.random.default_rng(5), origin=(x0, y0), frame_size=(480, 320)
        )
        inner = (slice(16, -16), slice(16, -16))  # kernels reach 3 sigma past the crop's edge
        assert np.abs(crop[inner].astype(int) - full[y0:y1, x0:x1][inner]).max() <= 1, corruption


def test_a_crop_off_the_block_grid_is_refused_for_block_codecs():
    with pytest.raises(C.CorruptionError, match="block grid"):
        C.corrupt(scene()[8:, :], Corruption("jpeg", 60), np.random.default_rng(0), origin=(0, 8))


def test_kinds_option():
    assert C.parse_kinds("jpeg:60/40,fog") == {"jpeg": (60.0, 40.0), "fog": C.SEVERITIES["fog"]}
    with pytest.raises(C.CorruptionError, match="unknown corruption 'haze'"):
        C.parse_kinds("haze")
    with pytest.raises(C.CorruptionError, match="numbers"):
        C.parse_kinds("jpeg:high")
    # A hostile severity would cost without bound (a streak kernel of 1e9 px, a billion drops): refused.
    for text in ("motion:1e9", "drops:1e6", "blur:-1", "jpeg:0", "fog:nan", "h264:0"):
        with pytest.raises(C.CorruptionError, match="must lie in"):
            C.parse_kinds(text)
    assert all(all(C.LIMITS[k][0] <= s <= C.LIMITS[k][1] for s in levels) for k, levels in C.SEVERITIES.items())


def test_a_kind_named_twice_runs_the_severities_of_both():
    assert C.parse_kinds("blur:1,noise:3,blur:3/1") == {"blur": (1.0, 3.0), "noise": (3.0,)}
    assert C.parse_kinds("jpeg:60/60") == {"jpeg": (60.0,)}
