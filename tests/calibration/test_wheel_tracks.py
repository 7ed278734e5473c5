"""The wheel tracks of a calibration file: `siwnet calibrate tracks` places them from the
ground geometry or from the ROI's width, `check` and `preview` show them, and files without
them stay valid."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from siwnet.calibration.preview import TRACK_BGR
from siwnet.calibration.reading import calibration_from_text, load_calibration
from siwnet.calibration.wheel_tracks import track_columns
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.calibrate import main as calibrate

# The bundled camera's ROI is 4 m wide on a 324-pixel BEV: 323 / 4 columns per metre.
COLUMNS_PER_M = 323 / 4


def test_bundled_camera_tracks_lie_under_the_wheels():
    calibration = load_calibration(DEFAULT_CAMERA)
    columns = track_columns(calibration, calibration.wheel_tracks)
    # Left wheels 0.775 m left of the centre line: 1.225 m from the ROI's left edge.
    assert np.mean(columns["left"]) == pytest.approx(1.225 * COLUMNS_PER_M, abs=1e-9)
    assert np.mean(columns["right"]) == pytest.approx(2.775 * COLUMNS_PER_M, abs=1e-9)
    for first, last in columns.values():
        assert last - first == pytest.approx(0.5 * COLUMNS_PER_M, abs=1e-9)
    # Mirror images of each other about the BEV's centre column.
    assert columns["left"][0] + columns["right"][1] == pytest.approx(323, abs=1e-9)


def test_file_without_tracks_stays_valid():
    old = "\n".join(line for line in DEFAULT_CAMERA.read_text().splitlines() if "wheel_tracks" not in line) + "\n"
    calibration = calibration_from_text(old, "old.yaml")
    assert calibration.wheel_tracks is None


def test_tracks_on_a_ground_file_and_check_shows_them(tmp_path, capsys, camera_info_path):
    path = tmp_path / "cam.yaml"
    assert (
        calibrate(
            [
                "ground",
                "--intrinsics",
                str(camera_info_path),
                "--height",
                "1.24",
                "--left",
                "2.5",
                "--right",
                "1.5",
                "-o",
                str(path),
            ]
        )
        == 0
    )
    assert calibrate(["tracks", str(path), "--track-width", "1.6", "--strip-width", "0.4"]) == 0
    calibration = load_calibration(path)
    left, right = track_columns(calibration, calibration.wheel_tracks).values()
    # An ROI reaching 2.5 m left: the left strip (0.6 ... 1.0 m left) is 1.5 ... 1.9 m from its edge.
    assert left == pytest.approx((1.5 * COLUMNS_PER_M, 1.9 * COLUMNS_PER_M), abs=1e-9)
    assert right == pytest.approx((3.1 * COLUMNS_PER_M, 3.5 * COLUMNS_PER_M), abs=1e-9)
    capsys.readouterr()
    assert calibrate(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert (
        "wheel tracks: 1.6 m apart, strips 0.4 m wide: left BEV columns 121.1 to 153.4; right BEV columns 250.3" in out
    )


def test_tracks_on_a_points_file_need_the_roi_width(tmp_path, capsys):
    path = tmp_path / "points.yaml"
    assert (
        calibrate(
            [
                "points",
                "--image-size",
                "1920x1024",
                "--points",
                "719,675",
                "1257,675",
                "1713,958",
                "263,958",
                "-o",
                str(path),
            ]
        )
        == 0
    )
    before = path.read_bytes()
    capsys.readouterr()
    assert calibrate(["tracks", str(path), "--track-width", "1.55"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--roi-width" in err
    assert path.read_bytes() == before  # a refused change leaves the file as it was
    assert calibrate(["tracks", str(path), "--track-width", "1.55", "--roi-width", "3.5"]) == 0
    calibration = load_calibration(path)
    left, right = track_columns(calibration, calibration.wheel_tracks).values()
    per_m = 323 / 3.5
    assert np.mean(left) == pytest.approx((1.75 - 0.775) * per_m, abs=1e-9)
    assert np.mean(right) == pytest.approx((1.75 + 0.775) * per_m, abs=1e-9)


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--track-width", "nan"], "finite"),
        (["--track-width", "5"], "track_width_m: 5"),
        (["--track-width", "1.55", "--strip-width", "2"], "do not overlap"),
        (["--track-width", "3.9"], "beyond the ROI"),
        (["--track-width", "1.55", "--roi-width", "4"], "leave --roi-width out"),
    ],
)
def test_bad_track_values_are_refused_in_one_line_and_change_nothing(tmp_path, capsys, argv, expected):
    path = tmp_path / "cam.yaml"
    path.write_bytes(DEFAULT_CAMERA.read_bytes())
    capsys.readouterr()
    assert calibrate(["tracks", str(path), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err, err
    assert path.read_bytes() == DEFAULT_CAMERA.read_bytes()


def test_preview_draws_each_track_on_the_bev_panel(tmp_path, repo_root):
    frame_path = min((repo_root / "examples" / "frames").glob("*.jpg"))
    output = tmp_path / "preview.png"
    assert calibrate(["preview", str(DEFAULT_CAMERA), str(frame_path), "-o", str(output)]) == 0
    picture = cv2.imread(str(output))
    frame_width = cv2.imread(str(frame_path)).shape[1]
    calibration = load_calibration(DEFAULT_CAMERA)
    scale = picture.shape[0] / 324
    panel_start = picture.shape[1] - round(324 * scale)
    middle_row = picture.shape[0] // 2
    for name, (first, _) in track_columns(calibration, calibration.wheel_tracks).items():
        x = panel_start + round((first + 0.5) * scale - 0.5)
        pixel = picture[middle_row, x].astype(int)
        assert np.abs(pixel - TRACK_BGR[name]).max() < 40, (name, pixel)
    assert panel_start > frame_width
