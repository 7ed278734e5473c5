"""The calibration file: save/load round trip, ROS camera_info compatibility, the
bundled camera, reduced-resolution calibrations and edge sampling."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from siwnet.calibration import geometry
from siwnet.calibration.calibration import CalibrationError
from siwnet.calibration.create import calibration_from_ground, calibration_from_points
from siwnet.calibration.reading import load_calibration, load_camera_info
from siwnet.calibration.sampling import sampling_at_edges
from siwnet.calibration.writing import save_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.calibrate import main as calibrate

# The layout ROS camera_calibration_parsers writes (integers where the value is whole),
# here with the raw SeeingThroughFog intrinsics (README: Calibration).
ROS_CAMERA_INFO = """\
image_width: 1920
image_height: 1024
camera_name: stereo_left
camera_matrix:
  rows: 3
  cols: 3
  data: [2612.86, 0, 966.525, 0, 2612.86, 508.297, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.567575, 0, 0, 0, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [2355.722801, 0, 988.138054, 0, 0, 2355.722801, 508.051838, 0, 0, 0, 1, 0]
"""


@pytest.fixture
def ros_file(tmp_path):
    path = tmp_path / "camera_info.yaml"
    path.write_text(ROS_CAMERA_INFO)
    return path


def test_ros_camera_info_loads_as_intrinsics(ros_file):
    info = load_camera_info(ros_file)
    assert (info.image_width, info.image_height, info.camera_name) == (1920, 1024, "stereo_left")
    assert np.array_equal(info.camera_matrix, [[2612.86, 0, 966.525], [0, 2612.86, 508.297], [0, 0, 1]])
    assert info.distortion_model == "plumb_bob"
    assert np.array_equal(info.distortion_coefficients, [-0.567575, 0, 0, 0, 0])
    assert info.extra["projection_matrix"]["data"][0] == 2355.722801


def test_ros_file_extended_in_place_keeps_its_keys(ros_file, tmp_path):
    output = tmp_path / "cam.yaml"
    assert calibrate(["ground", "--intrinsics", str(ros_file), "--height", "1.24", "-o", str(output)]) == 0
    calibration = load_calibration(output)
    assert calibration.has_distortion
    assert calibration.extra["rectification_matrix"]["data"] == [1, 0, 0, 0, 1, 0, 0, 0, 1]
    # The extended file is still a camera_info file for tools that read only those keys.
    again = load_camera_info(output)
    assert np.array_equal(again.camera_matrix, calibration.camera_matrix)
    assert np.array_equal(again.distortion_coefficients, [-0.567575, 0, 0, 0, 0])


def test_save_and_load_round_trip(tmp_path, camera_info_path):
    info = load_camera_info(camera_info_path)
    original = calibration_from_ground(
        info, 1.3, 7.0, 16.0, 1.8, 2.2, pitch_deg=1.2, roll_deg=-0.4, yaw_deg=0.6, bev_size=(300, 320)
    )
    path = tmp_path / "cam.yaml"
    save_calibration(original, path)
    loaded = load_calibration(path)
    for field in dataclasses.fields(original):
        a, b = getattr(original, field.name), getattr(loaded, field.name)
        if isinstance(a, np.ndarray):
            assert np.allclose(a, b, rtol=1e-11, atol=1e-12), field.name
        else:
            assert a == b, field.name
    # Saving what was loaded gives the same bytes: the stored form is stable.
    second = tmp_path / "again.yaml"
    save_calibration(loaded, second)
    assert second.read_bytes() == path.read_bytes()


def test_ground_calibration_without_a_camera_matrix_is_refused_in_one_line(camera_info_path):
    info = dataclasses.replace(load_camera_info(camera_info_path), camera_matrix=None, distortion_coefficients=None)
    with pytest.raises(CalibrationError, match="camera_matrix: missing") as caught:
        calibration_from_ground(info, 1.3, 7.0, 16.0, 1.8, 2.2)
    assert "\n" not in str(caught.value)


def test_bundled_camera_equals_the_example_and_is_reproduced_by_the_command(tmp_path, repo_root, camera_info_path):
    example = repo_root / "examples" / "camera.yaml"
    assert Path(DEFAULT_CAMERA).read_bytes() == example.read_bytes()
    output = tmp_path / "camera.yaml"
    argv = [
        "ground",
        "--intrinsics",
        str(camera_info_path),
        "--height",
        "1.24",
        "--near",
        "6.5",
        "--far",
        "17.5",
        "--left",
        "2",
        "--right",
        "2",
        "-o",
        str(output),
    ]
    assert calibrate(argv) == 0
    assert calibrate(["tracks", str(output), "--track-width", "1.55", "--strip-width", "0.5"]) == 0
    assert output.read_bytes() == example.read_bytes()


def test_bundled_camera_has_the_design_geometry():
    calibration = load_calibration(DEFAULT_CAMERA)
    assert calibration.image_size == (1920, 1024)
    assert calibration.bev_size == (324, 324)
    assert not calibration.has_distortion
    assert np.abs(calibration.roi_image_points - [[719, 675], [1257, 675], [1713, 958], [263, 958]]).max() < 2
    assert calibration.mount["height_m"] == 1.24


def test_save_refuses_an_invalid_calibration_and_keeps_the_old_file(tmp_path):
    path = tmp_path / "cam.yaml"
    good = calibration_from_points((640, 480), [[200, 200], [440, 200], [620, 470], [20, 470]])
    save_calibration(good, path)
    before = path.read_bytes()
    bad = dataclasses.replace(good, bev_from_image=good.bev_from_image * [[1, 1, 1], [1, 1, 1.01], [1, 1, 1]])
    with pytest.raises(CalibrationError, match="bev_from_image"):
        save_calibration(bad, path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["cam.yaml"]


def test_sampling_at_edges_of_the_bundled_camera():
    calibration = load_calibration(DEFAULT_CAMERA)
    near, far = sampling_at_edges(calibration)
    corners = calibration.roi_image_points
    assert near == pytest.approx(np.linalg.norm(corners[2] - corners[3]) / 323, rel=1e-9)
    assert far == pytest.approx(np.linalg.norm(corners[1] - corners[0]) / 323, rel=1e-9)
    assert 4.4 < near < 4.6 and 1.6 < far < 1.7
    near_half, far_half = sampling_at_edges(calibration.scaled(2))
    assert near_half == pytest.approx(near / 2, rel=1e-9) and far_half == pytest.approx(far / 2, rel=1e-9)


@pytest.mark.parametrize("factor", [2, 4, 8])
def test_scaled_calibration_follows_reduced_decoding(factor):
    calibration = load_calibration(DEFAULT_CAMERA)
    scaled = calibration.scaled(factor)
    assert scaled.image_size == (-(-1920 // factor), -(-1024 // factor))
    # Reduced pixel i averages full pixels factor*i .. factor*i + factor-1.
    bev_points = np.random.default_rng(factor).uniform(0, 323, size=(30, 2))
    full = geometry.apply_homography(calibration.image_from_bev, bev_points)
    reduced = geometry.apply_homography(scaled.image_from_bev, bev_points)
    assert np.abs(reduced - (full - (factor - 1) / 2) / factor).max() < 1e-9
    # The scaled intrinsics agree with the scaled mapping of the ground.
    image_from_ground = geometry.image_from_ground(scaled.camera_matrix, 1.24)
    ground_roi = geometry.ground_roi_points(6.5, 17.5, 2.0, 2.0)
    assert np.abs(geometry.apply_homography(image_from_ground, ground_roi) - scaled.roi_image_points).max() < 1e-6


def test_scaled_refuses_unsupported_factors():
    with pytest.raises(CalibrationError, match="1, 2, 4, 8"):
        load_calibration(DEFAULT_CAMERA).scaled(3)
