"""Ground-plane geometry: the design's SeeingThroughFog corners, mount signs against
hand-worked cases, and homography round trips."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from siwnet.calibration import geometry

# The rectified SeeingThroughFog stereo-left camera.
K = np.array([[2355.722801, 0, 988.138054], [0, 2355.722801, 508.051838], [0, 0, 1]])
FX, CX, CY = K[0, 0], K[0, 2], K[1, 2]
HEIGHT = 1.24
DESIGN_CORNERS = np.array([[719, 675], [1257, 675], [1713, 958], [263, 958]], dtype=float)
ROI = geometry.ground_roi_points(near=6.5, far=17.5, left=2.0, right=2.0)


def project(ground_points, **mount):
    return geometry.apply_homography(geometry.image_from_ground(K, HEIGHT, **mount), ground_points)


def test_seeingthroughfog_roi_lands_on_the_design_corners():
    corners = project(ROI)
    assert np.abs(corners - DESIGN_CORNERS).max() < 2.0


def test_flat_camera_matches_pinhole_formula():
    # Zero rotation: u = cx - f*y/x, v = cy + f*h/x for a road point (x ahead, y left).
    x, y = 9.0, 1.5
    u, v = project([[x, y]])[0]
    assert u == pytest.approx(CX - FX * y / x, abs=1e-9)
    assert v == pytest.approx(CY + FX * HEIGHT / x, abs=1e-9)


def test_pitch_down_moves_the_road_up_by_the_hand_worked_amount():
    pitch = 3.0
    x = 10.0
    u, v = project([[x, 0.0]], pitch_deg=pitch)[0]
    # The point lies atan(h/x) below the horizontal, so atan(h/x) - pitch below the axis.
    assert v == pytest.approx(CY + FX * math.tan(math.atan(HEIGHT / x) - math.radians(pitch)), abs=1e-6)
    assert u == pytest.approx(CX, abs=1e-9)
    assert np.all(project(ROI, pitch_deg=pitch)[:, 1] < project(ROI)[:, 1])


def test_yaw_left_moves_the_road_right_by_the_hand_worked_amount():
    yaw = 2.0
    x = 10.0
    u, v = project([[x, 0.0]], yaw_deg=yaw)[0]
    # Turned left by yaw, a point dead ahead sits yaw to the right of the optical axis.
    assert u == pytest.approx(CX + FX * math.tan(math.radians(yaw)), abs=1e-6)
    assert v == pytest.approx(CY + FX * HEIGHT / (x * math.cos(math.radians(yaw))), abs=1e-6)
    assert np.all(project(ROI, yaw_deg=yaw)[:, 0] > project(ROI)[:, 0])


def test_roll_lowering_the_right_side_turns_the_road_the_hand_worked_way():
    roll = 2.0
    x = 10.0
    u, v = project([[x, 0.0]], roll_deg=roll)[0]
    # The point straight below-ahead moves right: u = cx + f*h*sin(roll)/x.
    assert u == pytest.approx(CX + FX * HEIGHT * math.sin(math.radians(roll)) / x, abs=1e-6)
    assert v == pytest.approx(CY + FX * HEIGHT * math.cos(math.radians(roll)) / x, abs=1e-6)
    flat, rolled = project(ROI), project(ROI, roll_deg=roll)
    # With the camera's right side lowered, the right of the road rises in the image.
    assert rolled[2, 1] < flat[2, 1]  # near-right up
    assert rolled[3, 1] > flat[3, 1]  # near-left down


def test_ground_from_image_inverts_image_from_ground():
    mount = dict(pitch_deg=1.5, roll_deg=-0.7, yaw_deg=0.4)
    points = np.random.default_rng(0).uniform([5, -3], [30, 3], size=(50, 2))
    image_points = project(points, **mount)
    back = geometry.apply_homography(geometry.ground_from_image(K, HEIGHT, **mount), image_points)
    assert np.abs(back - points).max() < 1e-9


def test_depth_is_negative_behind_the_camera_and_far_points_approach_the_horizon():
    # Yawed 80 degrees left, a road point ahead and to the right lies behind the camera.
    yawed = geometry.image_from_ground(K, HEIGHT, yaw_deg=80.0)
    depth = geometry.homogeneous_scale(yawed, [[6.5, 30.0], [6.5, -2.0]])
    assert depth[0] > 0 > depth[1]
    # Pitched down by 2 degrees the horizon line is at v = cy - f*tan(2 deg).
    horizon_v = CY - FX * math.tan(math.radians(2.0))
    far_v = project([[1e6, 0.0]], pitch_deg=2.0)[0, 1]
    assert far_v == pytest.approx(horizon_v, abs=0.01)
    assert geometry.homogeneous_scale(geometry.image_from_ground(K, HEIGHT, pitch_deg=2.0), [[17.5, 0.0]])[0] == (
        pytest.approx(17.5 * math.cos(math.radians(2.0)) + HEIGHT * math.sin(math.radians(2.0)))
    )


def test_bev_from_image_points_maps_corners_to_pixel_centres():
    corners = project(ROI)
    bev_from_image = geometry.bev_from_image_points(corners, (324, 300))
    mapped = geometry.apply_homography(bev_from_image, corners)
    assert np.abs(mapped - [[0, 0], [323, 0], [323, 299], [0, 299]]).max() < 1e-9


def test_bev_image_bev_round_trip_is_within_a_micro_pixel():
    bev_from_image = geometry.bev_from_image_points(project(ROI), (324, 324))
    image_from_bev = np.linalg.inv(bev_from_image)
    grid = np.stack(np.meshgrid(np.linspace(-10, 333, 40), np.linspace(-10, 333, 40)), -1).reshape(-1, 2)
    back = geometry.apply_homography(bev_from_image, geometry.apply_homography(image_from_bev, grid))
    assert np.abs(back - grid).max() < 1e-6


@pytest.mark.parametrize("seed", range(20))
def test_homography_from_points_agrees_with_opencv(seed):
    rng = np.random.default_rng(seed)
    source = rng.uniform(0, 1900, size=(4, 2))
    target = rng.uniform(0, 320, size=(4, 2))
    try:
        expected = cv2.getPerspectiveTransform(source.astype(np.float32), target.astype(np.float32))
    except cv2.error:
        pytest.skip("degenerate random points")
    ours = geometry.homography_from_points(source, target)
    # cv2 works on float32 points; compare the mappings rather than raw entries.
    assert np.abs(geometry.apply_homography(ours, source) - target).max() < 1e-6
    probe = rng.uniform(0, 1900, size=(20, 2))
    expected_points = geometry.apply_homography(expected / expected[2, 2], probe)
    ours_points = geometry.apply_homography(ours, probe)
    finite = np.all(np.abs(expected_points) < 1e5, axis=1)
    assert np.allclose(ours_points[finite], expected_points[finite], rtol=1e-3, atol=1e-2)
