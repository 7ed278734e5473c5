"""The frame checks between decode and warp: no view of the road, and scan damage the decoder cannot see.

Damage: seeded bit flips and inserted bytes in the example frames (1920x1024, the bundled
camera and int8 model); every copy the strict decoder accepts and the checks pass must
give a friction within 0.01 of the clean frame's, but for at most the number measured on
this seed. Clean frames: the example frames, synthetic frames and scikit-image's
photographs written as JPEG of several qualities, chroma subsamplings, progressive, with
restart markers, and as PNG, decoded in full and at 1/2: none may be refused
(benchmarks/frame_checks.py runs the same on more than 1,000 frames).
"""

from __future__ import annotations

import random
import re

import cv2
import numpy as np
import pytest

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import DEFAULT_INT8_MODEL
from siwnet.runtime import frame_checks, frames
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.frames import FrameError

pytest.importorskip("simplejpeg")

TOLERANCE = 0.01
MUTATIONS_PER_KIND = 48
# Measured on this seed: ok rows further off than TOLERANCE, out of 2 x 48 damaged copies (6
# of them; 17 without the frame checks). benchmarks/corrupt_frames.py has the rates over more seeds.
MISSED_AT_MOST = 6


@pytest.fixture(scope="module")
def estimator():
    return FrictionEstimator(DEFAULT_INT8_MODEL, DEFAULT_CAMERA, threads=2)


@pytest.fixture(scope="module")
def checks():
    return frame_checks.FrameChecks(load_calibration(DEFAULT_CAMERA))


@pytest.fixture(scope="module")
def example_frames(repo_root) -> list[bytes]:
    return [path.read_bytes() for path in sorted((repo_root / "examples" / "frames").glob("*.jpg"))]


def refusal(checks, frame, data=None) -> str:
    with pytest.raises(frame_checks.UnusableFrameError) as caught:
        checks.check(frame, data)
    reason = str(caught.value)
    assert "\n" not in reason and not re.search(r"\d", reason), reason  # words a person understands, no numbers
    return reason


def test_black_white_and_uniform_frames_are_no_view_of_the_road(checks):
    for value, word in ((0, "black"), (2, "black"), (255, "white"), (253, "white"), (128, "uniform"), (40, "uniform")):
        frame = np.full((1024, 1920, 3), value, np.uint8)
        reason = refusal(checks, frame, cv2.imencode(".jpg", frame)[1].tobytes())
        assert reason.startswith("no view of the road: the whole frame is") and word in reason, reason


def test_a_uniform_frame_with_sensor_noise_is_still_uniform(checks):
    rng = np.random.default_rng(3)
    frame = np.clip(120 + rng.normal(0, 0.8, (1024, 1920, 3)), 0, 255).astype(np.uint8)
    assert "uniform" in refusal(checks, frame)


def test_a_covered_roi_in_a_real_frame_is_refused_with_the_road_region_named(checks, example_frames):
    frame = frames.decode_frame(example_frames[0])
    frame[640:] = 128  # the ROI (rows 675 ... 958) painted grey, the rest of the picture intact
    assert "the road region is uniform" in refusal(checks, frame)
    dark = frames.decode_frame(example_frames[1])
    dark[600:] = (dark[600:] * 0.02).astype(np.uint8)
    assert "the road region is" in refusal(checks, dark)


def test_dim_and_bright_but_usable_frames_pass(checks, example_frames):
    frame = frames.decode_frame(example_frames[2]).astype(np.float32)
    for gain in (0.75, 1.3):
        checks.check(np.clip(frame * gain, 0, 255).astype(np.uint8))


def test_a_picture_too_dark_or_without_contrast_is_refused_in_words(checks, example_frames):
    """What the model cannot read the road from gets a reason, never a friction (siwnet robustness: fog at 80%
    contrast loss and low light at x0.15 moved the bundled model's friction by 0.46 and 0.28 at the median)."""
    from siwnet.labelled import corruptions

    for data in example_frames:
        frame = frames.decode_frame(data)
        dark = np.clip(frame.astype(np.float32) * 0.25, 0, 255).astype(np.uint8)
        assert refusal(checks, dark).startswith("too dark to see the road")
        dim = corruptions.corrupt(frame, corruptions.Corruption("low-light", 0.1), np.random.default_rng(0))
        assert refusal(checks, dim).startswith("too dark to see the road")
        fogged = corruptions.fog(frame, 0.85)
        assert refusal(checks, fogged).startswith("no contrast: fog or a covered lens")
        assert not any(ch.isdigit() for ch in refusal(checks, fogged))  # words, not numbers
    # A BEV image (no calibration) of a uniform snow road is not a scene: only the road view checks apply.
    bev_checks = frame_checks.FrameChecks(None)
    bev_checks.check(corruptions.fog(frames.decode_frame(example_frames[0])[700:1000, 600:1300], 0.6))


def clean_encodings(image: np.ndarray) -> list[bytes]:
    subsampling_444 = [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444]
    settings = [[cv2.IMWRITE_JPEG_QUALITY, q] for q in (40, 75, 95)]
    settings += [[cv2.IMWRITE_JPEG_QUALITY, q, *subsampling_444] for q in (40, 95)]
    settings += [
        [cv2.IMWRITE_JPEG_QUALITY, 75, cv2.IMWRITE_JPEG_PROGRESSIVE, 1],
        [cv2.IMWRITE_JPEG_QUALITY, 75, cv2.IMWRITE_JPEG_RST_INTERVAL, 120],
    ]
    encoded = [cv2.imencode(".jpg", image, parameters)[1].tobytes() for parameters in settings]
    return encoded + [cv2.imencode(".png", image)[1].tobytes()]


@pytest.mark.slow
def test_clean_frames_are_never_refused(checks, example_frames, tmp_path):
    from siwnet.synth.dataset import write_dataset

    write_dataset(tmp_path / "synth", 4, 23, load_calibration(DEFAULT_CAMERA), workers=1, drive_frames=1)
    synthetic = [frames.decode_frame(p.read_bytes()) for p in sorted((tmp_path / "synth" / "frames").glob("*.jpg"))]
    images = [frames.decode_frame(data) for data in example_frames] + synthetic
    try:
        import skimage.data

        images += [
            cv2.resize(
                np.asarray(getattr(skimage.data, name)())[..., ::-1].copy(), (1920, 1024), interpolation=cv2.INTER_CUBIC
            )
            for name in ("astronaut", "coffee", "chelsea", "rocket")
        ]
    except ImportError:  # the dev extra brings scikit-image; without it the example frames alone
        pass
    refused = []
    for index, image in enumerate(images):
        for data in example_frames[index : index + 1] + clean_encodings(image):
            for reduction in (1, 2):
                try:
                    checks.check(frames.decode_frame(data, reduction), data)
                except frame_checks.UnusableFrameError as error:
                    refused.append(f"image {index}, 1/{reduction}: {error}")
    assert not refused


@pytest.mark.slow
def test_scan_damage_the_decoder_cannot_see_rarely_gives_an_ok_row_off_by_more_than_a_hundredth(
    estimator, example_frames, damaged_jpeg
):
    clean = [estimator.decode(data) for data in example_frames]
    friction = [estimator.estimate(frame).friction for frame in clean]
    rng = random.Random(29)
    missed, refused = [], 0
    for kind in ("bit flip", "inserted bytes"):
        for index in range(MUTATIONS_PER_KIND):
            which = index % len(example_frames)
            damaged = damaged_jpeg(example_frames[which], kind, rng)
            try:
                frame = estimator.check(estimator.decode(damaged), damaged)
            except frame_checks.UnusableFrameError:
                refused += 1
                continue
            except FrameError:
                continue
            difference = abs(estimator.estimate(frame).friction - friction[which])
            if difference > TOLERANCE:
                missed.append(f"{kind} {index}: {difference:.3f}")
    assert refused > 0  # the checks did see damage the decoder let through
    assert len(missed) <= MISSED_AT_MOST, missed


def test_a_dc_step_at_the_reduced_decode_scale_is_seen(checks, example_frames):
    """A constant shift of every MCU after one (as a DC error leaves it), at 1/2 scale, in luma and in chroma."""
    frame = frames.decode_frame(example_frames[3], 2)  # 960x512: an 8x8 MCU of a 4:2:0 frame
    for shift in ((12, 12, 12), (16, 0, 0), (0, 0, 16)):
        damaged = frame.astype(np.int16)
        start_row, start_column = 20 * 8, 57 * 8  # MCU row 20, column 57: in the sky, above the ROI
        damaged[start_row : start_row + 8, start_column:] += shift
        damaged[start_row + 8 :] += shift
        damaged = np.clip(damaged, 0, 255).astype(np.uint8)
        assert "damaged JPEG data" in refusal(checks, damaged, example_frames[3])
    checks.check(frame, example_frames[3])


def test_jpeg_mcu_size_reads_the_sampling_factors():
    image = np.zeros((64, 64, 3), np.uint8)
    assert frame_checks.jpeg_mcu_size(cv2.imencode(".jpg", image)[1].tobytes()) == (16, 16)
    data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444])[1]
    assert frame_checks.jpeg_mcu_size(data.tobytes()) == (8, 8)
    assert frame_checks.jpeg_mcu_size(cv2.imencode(".png", image)[1].tobytes()) is None
    assert frame_checks.jpeg_mcu_size(b"\xff\xd8\xff") is None


def test_sharpness_falls_with_blur_but_not_with_jpeg_or_exposure(checks, example_frames):
    """The scene's sharpness (for a model's sharpness bands): every example frame's clear value lies
    above a 2 px blur's and a 3 px blur's (0.39-0.50, 0.28-0.31, 0.25-0.27); JPEG q60 and a 10%
    exposure step stay near."""
    from siwnet.labelled import corruptions
    from siwnet.labelled.corruptions import Corruption

    rng = np.random.default_rng(5)
    for data in example_frames:
        frame = frames.decode_frame(data)
        clear = checks.check(frame, data)["sharpness"]
        reread = frames.decode_frame(cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 60])[1].tobytes())
        brighter = corruptions.corrupt(frame, Corruption("exposure", 1.1), rng)
        blurred = [checks.check(corruptions.corrupt(frame, Corruption("blur", s), rng))["sharpness"] for s in (2, 3)]
        assert clear > 0.38 and blurred[0] < 0.31 and blurred[1] < 0.28 and clear - blurred[0] > 0.09
        for changed in (reread, brighter):  # the largest change on these frames: 0.028 (JPEG q60)
            assert abs(checks.check(changed)["sharpness"] - clear) < 0.04


def test_sharpness_is_not_measured_on_a_reduced_decode(checks, example_frames):
    """At 1/2 scale the detail it reads is gone: NaN, never a value of another scale."""
    measures = checks.check(frames.decode_frame(example_frames[0], 2), example_frames[0])
    assert np.isnan(measures["sharpness"]) and measures["range"] > 64
    assert frame_checks.sharpness_samples(8, 1024) is None  # narrower than the long step: none
    unasked = frame_checks.FrameChecks(load_calibration(DEFAULT_CAMERA), measure_sharpness=False)
    assert np.isnan(unasked.check(frames.decode_frame(example_frames[0]), example_frames[0])["sharpness"])
