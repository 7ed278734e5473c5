"""Training data set: the calibrated path equals the runtime's BevWarp, the uncalibrated
path resizes BEV crops, augmentation and tensors match their definitions."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from siwnet.calibration.calibration import FrameError  # noqa: E402
from siwnet.calibration.reading import load_calibration  # noqa: E402
from siwnet.calibration.warp import BevWarp  # noqa: E402
from siwnet.cameras import DEFAULT_CAMERA  # noqa: E402
from siwnet.labelled.labels import read_labels  # noqa: E402
from siwnet.runtime.frames import decode_frame, read_frame_bytes  # noqa: E402
from siwnet.synth.drawing import FrameDrawer  # noqa: E402
from siwnet.synth.scene import Vehicle, make_frame, plain_drive  # noqa: E402
from siwnet.synth.view import CameraView  # noqa: E402
from siwnet.training.data import (  # noqa: E402
    BevDataset,
    augment_bev,
    bev_to_tensor,
    channel_mean_std,
    jitter_colour,
)

MEAN = (0.39497562, 0.37916522, 0.35401782)
STD = (0.12773657, 0.12749068, 0.12992096)


@dataclass
class Settings:
    hflip: bool = True
    rotation_deg: float = 4.0
    colour_jitter: float = 0.1


@pytest.fixture(scope="module")
def calibration():
    return load_calibration(DEFAULT_CAMERA)


@pytest.fixture(scope="module")
def full_frames(tmp_path_factory, calibration):
    """Two rendered 1920x1024 road frames (snow, and wet with a vehicle ahead) and their labels."""
    folder = tmp_path_factory.mktemp("frames")
    drawer = FrameDrawer(CameraView(calibration))
    specs = [
        make_frame(plain_drive("snow", track_state="wet"), seed=1, track_wear=0.5),
        make_frame(plain_drive("wet"), seed=2, vehicle=Vehicle(12.0, 0.2, 1.8, 1.5, 4.5, "blue")),
    ]
    rows = ["image,grip"]
    for index, spec in enumerate(specs):
        frame = drawer.draw(spec)
        cv2.imwrite(str(folder / f"{index}.jpg"), frame.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        rows.append(f"{index}.jpg,{frame.grip:.2f}")
    (folder / "labels.csv").write_text("\n".join(rows) + "\n")
    return read_labels(folder / "labels.csv")


def test_calibrated_dataset_returns_exactly_the_runtime_warp(full_frames, calibration):
    dataset = BevDataset(full_frames.frames, calibration)
    warp = BevWarp(calibration)
    assert len(dataset) == 2
    for index, frame in enumerate(full_frames.frames):
        expected = warp.warp(decode_frame(read_frame_bytes(frame.image)))
        bev, target = dataset[index]
        assert bev.dtype == np.uint8 and bev.shape == (324, 324, 3)
        assert np.array_equal(bev, expected)
        assert target == pytest.approx((frame.grip - 0.09) / 0.73)
        assert dataset.friction(index) == pytest.approx(target)


def test_uncalibrated_dataset_resizes_bev_crops_with_area_interpolation(tmp_path):
    rng = np.random.default_rng(0)
    crops = [rng.integers(0, 256, size=(400 + 20 * i, 380, 3), dtype=np.uint8) for i in range(2)]
    rows = []
    for index, crop in enumerate(crops):
        cv2.imwrite(str(tmp_path / f"crop{index}.png"), crop)
        rows.append(f"crop{index}.png,0.{index + 3}")
    exact = np.full((324, 324, 3), 77, np.uint8)
    cv2.imwrite(str(tmp_path / "exact.png"), exact)
    rows.append("exact.png,0.5")
    (tmp_path / "labels.csv").write_text("\n".join(rows) + "\n")
    dataset = BevDataset(read_labels(tmp_path / "labels.csv").frames)
    for index, crop in enumerate(crops):
        assert np.array_equal(dataset.bev(index), cv2.resize(crop, (324, 324), interpolation=cv2.INTER_AREA))
    assert np.array_equal(dataset.bev(2), exact)


def test_cache_keeps_bevs_and_protects_them(tmp_path):
    image = np.full((324, 324, 3), 120, np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), image)
    (tmp_path / "labels.csv").write_text("a.png,0.4\n")
    frames = read_labels(tmp_path / "labels.csv").frames
    cached = BevDataset(frames, cache=True)
    cached.preload()
    (tmp_path / "a.png").unlink()  # read once: the file is no longer needed
    first = cached.bev(0)
    assert first is cached.bev(0) and not first.flags.writeable
    assert np.array_equal(first, image)
    uncached = BevDataset(frames, cache=False)
    with pytest.raises(FrameError, match="labels line 1"):
        uncached.bev(0)


def test_unreadable_image_names_the_file_and_line(tmp_path):
    (tmp_path / "broken.jpg").write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    (tmp_path / "labels.csv").write_text("image,grip\nbroken.jpg,0.3\n")
    dataset = BevDataset(read_labels(tmp_path / "labels.csv").frames)
    with pytest.raises(FrameError, match=r"broken\.jpg \(labels line 2\)"):
        dataset.bev(0)


def test_calibrated_dataset_refuses_frames_of_another_size(tmp_path, calibration):
    cv2.imwrite(str(tmp_path / "small.jpg"), np.zeros((512, 960, 3), np.uint8))
    (tmp_path / "labels.csv").write_text("small.jpg,0.3\n")
    dataset = BevDataset(read_labels(tmp_path / "labels.csv").frames, calibration)
    with pytest.raises(ValueError, match="labels line 1"):
        dataset.bev(0)


def test_bev_to_tensor_is_rgb_normalised_chw():
    bev = np.zeros((4, 5, 3), np.uint8)
    bev[..., 0], bev[..., 1], bev[..., 2] = 10, 128, 250  # B, G, R
    bev[1, 2] = (0, 0, 255)
    tensor = bev_to_tensor(bev, MEAN, STD)
    assert tensor.shape == (3, 4, 5) and tensor.dtype == torch.float32
    expected_rgb = [(250 / 255 - MEAN[0]) / STD[0], (128 / 255 - MEAN[1]) / STD[1], (10 / 255 - MEAN[2]) / STD[2]]
    for channel, value in enumerate(expected_rgb):
        assert float(tensor[channel, 0, 0]) == pytest.approx(value, rel=1e-6)
    assert float(tensor[0, 1, 2]) == pytest.approx((1.0 - MEAN[0]) / STD[0], rel=1e-6)
    batch = bev_to_tensor(np.stack([bev, bev[::-1]]), MEAN, STD)
    assert batch.shape == (2, 3, 4, 5)
    assert torch.equal(batch[0], tensor) and torch.equal(batch[1], tensor.flip(1))
    with pytest.raises(ValueError, match="uint8"):
        bev_to_tensor(bev.astype(np.float32), MEAN, STD)


def test_augmentation_is_seeded_and_each_part_does_what_it_says(full_frames, calibration):
    bev = BevDataset(full_frames.frames, calibration).bev(0)
    first = augment_bev(bev, np.random.default_rng(3), Settings())
    again = augment_bev(bev, np.random.default_rng(3), Settings())
    assert np.array_equal(first, again) and first.shape == bev.shape and first.dtype == np.uint8
    assert not np.array_equal(first, augment_bev(bev, np.random.default_rng(4), Settings()))

    # Flip only: an exact mirror about half of the time.
    flips = [augment_bev(bev, np.random.default_rng(seed), Settings(True, 0.0, 0.0)) for seed in range(40)]
    mirrored = sum(np.array_equal(out, bev[:, ::-1]) for out in flips)
    unchanged = sum(np.array_equal(out, bev) for out in flips)
    assert mirrored + unchanged == 40 and 10 <= mirrored <= 30

    # Rotation only: turns the picture (a centred bar tilts) but keeps its centre.
    bar = np.zeros((324, 324, 3), np.uint8)
    bar[:, 157:167] = 255
    rotated = [augment_bev(bar, np.random.default_rng(seed), Settings(False, 4.0, 0.0)) for seed in range(20)]
    angles = []
    for out in rotated:
        grey = out[..., 0].astype(np.float64)
        top = (grey[20] * np.arange(324)).sum() / grey[20].sum()
        bottom = (grey[303] * np.arange(324)).sum() / grey[303].sum()
        angles.append(np.degrees(np.arctan2(top - bottom, 283)))
        assert out[161, 161, 0] == 255
    assert max(abs(a) for a in angles) <= 4.05 and max(abs(a) for a in angles) > 1.0

    # Colour jitter only: the mean brightness moves by at most the brightness factor range.
    grey_bev = np.full((324, 324, 3), 100, np.uint8)
    means = [augment_bev(grey_bev, np.random.default_rng(seed), Settings(False, 0.0, 0.1)).mean() for seed in range(30)]
    assert 89.5 <= min(means) < 97 and 103 < max(means) <= 110.5


def test_colour_jitter_matches_its_definition():
    pixel = np.array([[[40, 120, 200]]], np.uint8)  # BGR
    out = jitter_colour(pixel, 1.0, 1.0, 0.0).astype(int)
    grey = round(0.114 * 40 + 0.587 * 120 + 0.299 * 200)
    assert np.all(np.abs(out - grey) <= 1)  # saturation 0: grey
    assert np.array_equal(jitter_colour(pixel, 1.0, 1.0, 1.0), pixel)
    doubled = jitter_colour(pixel, 2.0, 1.0, 1.0)
    assert doubled.tolist() == [[[80, 240, 255]]]
    flat = jitter_colour(np.array([[[10, 10, 10]], [[90, 90, 90]]], np.uint8), 1.0, 0.0, 1.0)
    assert np.all(flat == 50)  # contrast 0: everything at the mean grey


def test_channel_mean_std_on_known_pixels(tmp_path):
    first = np.zeros((324, 324, 3), np.uint8)
    first[..., 2] = 255  # red
    second = np.zeros((324, 324, 3), np.uint8)
    second[..., 1] = 51  # a little green
    for name, image in (("a.png", first), ("b.png", second)):
        cv2.imwrite(str(tmp_path / name), image)
    (tmp_path / "labels.csv").write_text("a.png,0.3\nb.png,0.5\n")
    mean, std = channel_mean_std(BevDataset(read_labels(tmp_path / "labels.csv").frames))
    assert mean == pytest.approx((0.5, 0.1, 0.0))
    assert std[0] == pytest.approx(0.5) and std[1] == pytest.approx(0.1) and std[2] == pytest.approx(1e-6)
