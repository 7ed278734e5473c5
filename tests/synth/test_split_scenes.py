"""Split scenes and per-wheel-track labels: `siwnet synth --split-scenes` draws roads whose
tracks differ (or whose ROI does while the tracks do not) and labels each track of the
camera file; without it a data set is what it was."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.synth import main as synth_main
from siwnet.labelled.labels import LabelsError, read_labels
from siwnet.synth.drawing import FrameDrawer
from siwnet.synth.scene import GRIP_RANGES, make_frame, plain_drive
from siwnet.synth.view import CameraView, scaled_calibration


@pytest.fixture(scope="module")
def drawer():
    small = scaled_calibration(load_calibration(DEFAULT_CAMERA), 480, 256)
    return FrameDrawer(CameraView(small), track_labels=True)


def track_grip(drawer, kind, side, road_state="dry", intensity=0.5):
    drive = plain_drive(road_state, split=kind, split_side=side)
    metadata = drawer.draw(dataclasses.replace(make_frame(drive, seed=4), split_intensity=intensity)).metadata
    return metadata["clean_grip_left"], metadata["clean_grip_right"], metadata


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_ice_in_one_track_labels_that_track_as_ice_and_the_other_as_the_road(drawer, side):
    left, right, metadata = track_grip(drawer, "ice_track", side, "dry", intensity=0.5)
    icy, bare = (left, right) if side > 0 else (right, left)
    ice_high, ice_low = GRIP_RANGES["ice"]
    dry_high, dry_low = GRIP_RANGES["dry"]
    assert ice_low <= icy <= ice_high and dry_low <= bare <= dry_high, (left, right)
    assert metadata["split"] == {"kind": "ice_track", "side": "left" if side > 0 else "right"}


def test_wet_left_dry_right_and_its_mirror(drawer):
    left, right, _ = track_grip(drawer, "wet_dry", 1.0, intensity=1.0)
    mirrored_left, mirrored_right, _ = track_grip(drawer, "wet_dry", -1.0, intensity=1.0)
    assert right - left > 0.15 and mirrored_left - mirrored_right > 0.15
    assert left == pytest.approx(mirrored_right, abs=0.02)


@pytest.mark.parametrize("kind", ["slush_ridge", "snow_edge"])
def test_ridge_and_edge_change_the_roi_but_not_the_tracks(drawer, kind):
    left, right, metadata = track_grip(drawer, kind, 1.0, "wet", intensity=0.5)
    plain_left, plain_right, _ = track_grip(drawer, None, 1.0, "wet")
    assert abs(left - right) < 0.02
    assert left == pytest.approx(plain_left, abs=0.02) and right == pytest.approx(plain_right, abs=0.02)
    assert metadata["track_coverage"].get(metadata["road_state"]) == pytest.approx(1.0, abs=0.02)


def test_split_scenes_in_a_data_set_leave_the_other_drives_as_they_were(tmp_path):
    plain, split = tmp_path / "plain", tmp_path / "split"
    common = ["--count", "12", "--seed", "21", "--drive-frames", "2", "--size", "480x256", "--workers", "1", "--quiet"]
    assert synth_main(["--out", str(plain), *common]) == 0
    assert synth_main(["--out", str(split), *common, "--split-scenes", "0.5"]) == 0
    assert read_labels(plain / "labels.csv").header == ("image", "grip", "timestamp", "group")
    labels = read_labels(split / "labels.csv")
    assert labels.header == ("image", "grip", "timestamp", "group", "grip_left", "grip_right") and labels.has_tracks
    records = [__import__("json").loads(line) for line in (split / "metadata.jsonl").read_text().splitlines()]
    kinds = [record["split"] for record in records]
    assert any(kinds) and not all(kinds)
    for record, frame in zip(records, labels.frames):
        same = (plain / record["image"]).read_bytes() == (split / record["image"]).read_bytes()
        assert same == (record["split"] is None), record["image"]
        assert frame.track_grip == {"left": record["grip_left"], "right": record["grip_right"]}
    # On an ordinary road both tracks read about the whole ROI's label (the lane's wheel tracks);
    # worn tracks and patches may make them differ, so the median is held, not every frame.
    ordinary = [f for f, r in zip(labels.frames, records) if r["split"] is None]
    assert np.median([abs(f.track_grip["left"] - f.track_grip["right"]) for f in ordinary]) < 0.03
    assert max(abs((f.track_grip["left"] + f.track_grip["right"]) / 2 - f.grip) for f in ordinary) < 0.06


def test_split_scenes_need_a_camera_with_tracks(tmp_path, capsys):
    text = "\n".join(line for line in DEFAULT_CAMERA.read_text().splitlines() if "wheel_tracks" not in line) + "\n"
    camera = tmp_path / "cam.yaml"
    camera.write_text(text)
    assert (
        synth_main(
            ["--out", str(tmp_path / "set"), "--count", "2", "--calib", str(camera), "--split-scenes", "0.5", "--quiet"]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "calibrate tracks" in err
    assert not (tmp_path / "set" / "labels.csv").exists()
    assert synth_main(["--out", str(tmp_path / "set"), "--count", "2", "--split-scenes", "1.5", "--quiet"]) == 2
    assert "from 0 to 1" in capsys.readouterr().err


def test_labels_reader_takes_track_columns_and_checks_them(tmp_path):
    (tmp_path / "a.jpg").write_bytes(b"x")
    good = tmp_path / "good.csv"
    good.write_text("image,grip,grip_left,grip_right\na.jpg,0.5,0.2,0.8\n")
    frame = read_labels(good).frames[0]
    assert frame.track_grip == {"left": 0.2, "right": 0.8}
    assert frame.track_friction["right"] == pytest.approx((0.8 - 0.09) / 0.73)
    old = tmp_path / "old.csv"
    old.write_text("a.jpg,0.5\n")
    assert read_labels(old).frames[0].track_grip is None and not read_labels(old).has_tracks
    bad = tmp_path / "bad.csv"
    bad.write_text("image,grip,grip_left,grip_right\na.jpg,0.5,nan,0.9\n")
    with pytest.raises(LabelsError, match=r"line 2: grip_left nan outside .*grip_right 0.9 outside"):
        read_labels(bad)
    half = tmp_path / "half.csv"
    half.write_text("image,grip,grip_left\na.jpg,0.5,0.2\n")
    with pytest.raises(LabelsError, match="grip_left without its other track"):
        read_labels(half)
