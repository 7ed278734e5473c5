"""Synthetic road scenes: repeatable, labels ordered by surface state, geometry that the
calibration's BEV warp agrees with, and the `siwnet synth` data set files."""

from __future__ import annotations

import dataclasses
import itertools
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from siwnet.calibration import geometry
from siwnet.calibration.calibration import CameraInfo
from siwnet.calibration.create import calibration_from_ground
from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.calibration.writing import save_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.synth import main as synth_main
from siwnet.labelled.labels import read_labels
from siwnet.model_contract import GRIP_RANGE
from siwnet.synth import SynthError
from siwnet.synth.contact_sheet import TILE_HEIGHT, contact_sheet
from siwnet.synth.dataset import write_dataset
from siwnet.synth.drawing import FrameDrawer
from siwnet.synth.ground import CENTRE_LINE, RIGHT_EDGE_LINE
from siwnet.synth.scene import (
    SURFACE_STATES,
    Vehicle,
    make_frame,
    plain_drive,
    plan_frames,
)
from siwnet.synth.view import CameraView, scaled_calibration

CAMERA_MATRIX = np.array([[2355.722801, 0, 988.138054], [0, 2355.722801, 508.051838], [0, 0, 1]])


@pytest.fixture(scope="module")
def calibration():
    return load_calibration(DEFAULT_CAMERA)


@pytest.fixture(scope="module")
def drawer(calibration):
    return FrameDrawer(CameraView(calibration))


@pytest.fixture(scope="module")
def small_calibration(calibration):
    return scaled_calibration(calibration, 480, 256)


def expected_bev_column(calibration, lateral_m: float, distances=(8.0, 12.0, 16.0)) -> np.ndarray:
    """BEV columns where the ground geometry puts a line `lateral_m` left of the camera."""
    mount = calibration.mount
    image_from_ground = geometry.image_from_ground(
        calibration.camera_matrix, mount["height_m"], mount["pitch_deg"], mount["roll_deg"], mount["yaw_deg"]
    )
    ground = np.array([[x, lateral_m] for x in distances])
    return geometry.apply_homography(calibration.bev_from_image @ image_from_ground, ground)[:, 0]


def bright_line_column(bev: np.ndarray, columns: slice, rows: slice) -> float:
    """Centroid column of the paint (the brightest pixels) inside a window of a dry-road BEV."""
    grey = cv2.cvtColor(bev, cv2.COLOR_BGR2GRAY).astype(np.float64)[rows, columns]
    threshold = 0.5 * (np.median(grey) + grey.max())
    weights = np.clip(grey - threshold, 0, None)
    assert weights.sum() > 0, "no paint found in the window"
    return columns.start + float((weights.sum(axis=0) * np.arange(grey.shape[1])).sum() / weights.sum())


# ----------------------------------------------------------------------- repeatability


@pytest.mark.slow
def test_same_seed_same_files_any_worker_count_other_seed_differs(tmp_path, small_calibration):
    first, again, other = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    write_dataset(first, 6, 5, small_calibration, workers=1)
    write_dataset(again, 6, 5, small_calibration, workers=2)
    write_dataset(other, 6, 6, small_calibration, workers=1)
    names = sorted(path.name for path in (first / "frames").iterdir())
    assert names == [f"{i:06d}.jpg" for i in range(6)]
    for name in names:
        assert (first / "frames" / name).read_bytes() == (again / "frames" / name).read_bytes()
    assert (first / "labels.csv").read_text() == (again / "labels.csv").read_text()
    assert (first / "metadata.jsonl").read_text() == (again / "metadata.jsonl").read_text()
    assert (first / "frames" / names[0]).read_bytes() != (other / "frames" / names[0]).read_bytes()
    assert (first / "labels.csv").read_text() != (other / "labels.csv").read_text()


def test_plan_is_a_prefix_and_drives_share_conditions():
    short, long = plan_frames(30, 9), plan_frames(120, 9)
    assert short == long[:30]
    drives = {}
    for frame in long:
        drives.setdefault(frame.group, []).append(frame)
    assert len(drives) >= 8
    previous_end = -np.inf
    for frames in drives.values():
        times = [frame.timestamp for frame in frames]
        assert all(b > a for a, b in itertools.pairwise(times))
        assert times[0] - previous_end > 600  # drives are well apart in time
        previous_end = times[-1]
        assert len({frame.drive for frame in frames}) == 1
        assert len({(frame.drive.road_state, frame.drive.lighting) for frame in frames}) == 1
    assert {frame.drive.road_state for frame in long} == set(SURFACE_STATES)
    singles = plan_frames(12, 9, drive_frames=1)
    assert len({frame.group for frame in singles}) == 12


# ------------------------------------------------------------------------------ labels


@pytest.mark.slow
def test_labels_are_ordered_dry_wet_slush_snow_ice_on_average(drawer):
    # Random drives of each road state (ten frames each, from different drives).
    picked = {state: [] for state in SURFACE_STATES}
    seen_groups = set()
    for frame in plan_frames(1500, 21):
        chosen = picked[frame.drive.road_state]
        if len(chosen) < 10 and frame.group not in seen_groups:
            chosen.append(frame)
            seen_groups.add(frame.group)
    means = {}
    for state, frames in picked.items():
        assert len(frames) == 10
        grips = [drawer.label(frame)[0] for frame in frames]
        assert all(GRIP_RANGE[0] <= grip <= GRIP_RANGE[1] for grip in grips)
        means[state] = float(np.mean(grips))
    assert means["dry"] > means["wet"] > max(means["slush"], means["snow"])
    assert min(means["slush"], means["snow"]) > means["ice"]


def test_label_follows_the_wheel_tracks_and_ignores_what_hides_them(drawer):
    # A snowy road whose tracks are worn down to wet asphalt grips more the more they are worn.
    drive = plain_drive("snow", track_state="wet")
    grips = [
        drawer.label(make_frame(drive, intensity=0.5, track_intensity=0.2, track_wear=wear))[1]
        for wear in (0.1, 0.5, 0.9)
    ]
    assert grips[0] < grips[1] < grips[2]
    # A vehicle ahead hides part of the ROI; the road under it keeps its grip.
    clear = make_frame(plain_drive("wet"), seed=4)
    hidden = dataclasses.replace(clear, vehicle=Vehicle(10.0, 0.0, 1.8, 1.5, 4.5, "red"))
    clear_frame, hidden_frame = drawer.draw(clear), drawer.draw(hidden)
    assert clear_frame.metadata["occlusion"] == 0.0
    assert 0.15 < hidden_frame.metadata["occlusion"] < 0.7
    assert hidden_frame.metadata["track_occlusion"] > 0.15
    assert hidden_frame.clean_grip == pytest.approx(clear_frame.clean_grip, abs=1e-6)
    assert not np.array_equal(clear_frame.image, hidden_frame.image)


# ---------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("lane_offset", [0.0, 0.2, -0.2])
def test_lane_markings_land_in_the_bev_where_the_ground_geometry_puts_them(calibration, drawer, lane_offset):
    drive = plain_drive("dry", lane_offset_m=lane_offset)
    frame = drawer.draw(make_frame(drive, seed=2, intensity=0.0))
    bev = BevWarp(calibration).warp(frame.image)
    width = calibration.bev_size[0]
    for line_y in (RIGHT_EDGE_LINE + lane_offset, CENTRE_LINE + lane_offset):
        expected = expected_bev_column(calibration, line_y)
        assert np.ptp(expected) < 0.5  # the road runs straight up the BEV
        column = float(expected.mean())
        window = slice(max(0, int(column) - 20), min(width, int(column) + 21))
        found = bright_line_column(bev, window, slice(0, calibration.bev_size[1]))
        assert found == pytest.approx(column, abs=1.5), (line_y, found, column)


def test_geometry_holds_for_a_tilted_camera_with_a_distorting_lens():
    info = CameraInfo(1920, 1024, "tilted", CAMERA_MATRIX, "plumb_bob", np.array([-0.12, 0.03, 0.0, 0.0, 0.0]))
    calibration = calibration_from_ground(info, 1.4, 6.5, 17.5, 2.0, 2.0, pitch_deg=2.0, roll_deg=0.7, yaw_deg=-1.5)
    small = scaled_calibration(calibration, 960, 512)
    view = CameraView(small)
    assert view.frame_map is not None
    frame = FrameDrawer(view).draw(make_frame(plain_drive("dry"), seed=3, intensity=0.0))
    bev = BevWarp(small).warp(frame.image)  # undistorts on the way
    expected = expected_bev_column(small, RIGHT_EDGE_LINE)
    column = float(expected.mean())
    found = bright_line_column(bev, slice(int(column) - 20, int(column) + 21), slice(0, 324))
    assert found == pytest.approx(column, abs=2.0)


def test_projection_agrees_with_the_ground_homography(calibration):
    view = CameraView(calibration)
    ground = np.array([[6.5, 2.0, 0.0], [17.5, -2.0, 0.0], [30.0, 0.5, 0.0]])
    assert np.allclose(
        view.project(ground), geometry.apply_homography(view.image_from_ground, ground[:, :2]), atol=1e-6
    )
    # Something 1.24 m up (the camera's height) projects onto the horizon row.
    high = view.project(np.array([[20.0, 0.0, calibration.mount["height_m"]]]))
    assert high[0, 1] == pytest.approx(calibration.camera_matrix[1, 2], abs=1e-6)


def test_a_camera_without_mount_cannot_render(calibration):
    with pytest.raises(SynthError, match="mount"):
        CameraView(dataclasses.replace(calibration, mount=None), source="cam.yaml")


# ------------------------------------------------------------------------------ files


def test_synth_command_writes_frames_labels_metadata_and_camera(tmp_path, capsys):
    out = tmp_path / "set"
    assert (
        synth_main(["--out", str(out), "--count", "5", "--seed", "3", "--size", "480x256", "--workers", "1", "--quiet"])
        == 0
    )
    assert "wrote 5 frames" in capsys.readouterr().out
    labels = read_labels(out / "labels.csv")
    assert labels.header == ("image", "grip", "timestamp", "group")
    assert len(labels) == 5
    camera = load_calibration(out / "camera.yaml")
    assert camera.image_size == (480, 256)
    for frame in labels.frames:
        image = cv2.imread(str(frame.image))
        assert image.shape == (256, 480, 3)
        assert BevWarp(camera).warp(image).shape == (324, 324, 3)
    times = [frame.timestamp for frame in labels.frames]
    assert times == sorted(times)
    records = [json.loads(line) for line in (out / "metadata.jsonl").read_text().splitlines()]
    assert [record["image"] for record in records] == [f"frames/{i:06d}.jpg" for i in range(5)]
    for record, frame in zip(records, labels.frames):
        assert record["grip"] == frame.grip and record["group"] == frame.group
        assert record["road_state"] in SURFACE_STATES
        assert sum(record["track_coverage"].values()) == pytest.approx(1.0, abs=0.01)
        assert 0.0 <= record["occlusion"] <= 1.0
        assert set(record["lighting"]) >= {"kind", "exposure", "shadow_fraction"}


def test_contact_sheet_shows_every_frame_beside_its_bev(tmp_path, small_calibration):
    write_dataset(tmp_path, 3, 2, small_calibration, workers=1)
    sheet = contact_sheet(tmp_path, columns=2)
    tile_width = round(480 * TILE_HEIGHT / 256) + 4 + TILE_HEIGHT
    assert sheet.shape == (2 * (TILE_HEIGHT + 26) + 6, 2 * tile_width + 6, 3)
    first_frame = cv2.imread(str(tmp_path / "frames" / "000000.jpg"))
    expected = cv2.resize(first_frame, (tile_width - 4 - TILE_HEIGHT, TILE_HEIGHT), interpolation=cv2.INTER_AREA)
    assert np.abs(sheet[:TILE_HEIGHT, : expected.shape[1]].astype(int) - expected).max() <= 1
    assert sheet[TILE_HEIGHT + 26 + 6 :, tile_width + 6 :].max() == 0  # the empty fourth tile


def test_synth_command_keeps_the_camera_file_and_refuses_to_overwrite(tmp_path, capsys, small_calibration):
    camera = tmp_path / "camera.yaml"
    save_calibration(small_calibration, camera)
    original = camera.read_bytes()
    args = ["--out", str(tmp_path), "--calib", str(camera), "--count", "2", "--workers", "1", "--quiet"]
    assert synth_main(args) == 0
    assert camera.read_bytes() == original  # rendering into the camera's own folder leaves it alone
    capsys.readouterr()
    assert synth_main(args) == 2
    assert "overwrite it or choose another folder" in capsys.readouterr().err
    assert synth_main(args + ["--overwrite"]) == 0


@pytest.mark.slow
def test_synth_command_bad_input_is_one_line_exit_2(tmp_path, calibration):
    no_mount = tmp_path / "no_mount.yaml"
    save_calibration(dataclasses.replace(calibration, mount=None, ground_roi_m=None, wheel_tracks=None), no_mount)
    cases = [
        (["--calib", str(no_mount)], "mount"),
        (["--size", "big"], "WIDTHxHEIGHT"),
        (["--count", "0"], "expected 1 ... 1000000 frames"),
        (["--calib", str(tmp_path / "missing.yaml")], "missing.yaml"),
    ]
    for extra, expected in cases:
        result = subprocess.run(
            [sys.executable, "-m", "siwnet", "synth", "--out", str(tmp_path / "out"), "--count", "1", *extra],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert result.returncode == 2, (extra, result.stderr)
        assert "Traceback" not in result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and expected in lines[0], (extra, lines)
    assert not (tmp_path / "out" / "labels.csv").exists()
