"""The BEV warp: agreement with cv2.warpPerspective, frame checks, a rendered road
texture warped back (with and without lens distortion), anti-aliasing and reduced decoding."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from siwnet.calibration import geometry
from siwnet.calibration.calibration import CameraInfo, FrameError
from siwnet.calibration.create import calibration_from_ground, calibration_from_points
from siwnet.calibration.ground_drawing import draw_ground_frame, road_texture
from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp, supersampling_for
from siwnet.cameras import DEFAULT_CAMERA

RECTIFIED = CameraInfo(
    1920, 1024, "stereo_left", np.array([[2355.722801, 0, 988.138054], [0, 2355.722801, 508.051838], [0, 0, 1]])
)
# The raw SeeingThroughFog camera, strong barrel distortion.
RAW = CameraInfo(
    1920,
    1024,
    "stereo_left_raw",
    np.array([[2612.86, 0, 966.525], [0, 2612.86, 508.297], [0, 0, 1]]),
    "plumb_bob",
    np.array([-0.567575, 0, 0, 0, 0]),
)
HEIGHT = 1.24


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(10 * np.log10(255.0**2 / np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)))


def smooth_frame(size=(1920, 1024), seed=0) -> np.ndarray:
    noise = np.random.default_rng(seed).integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
    return cv2.GaussianBlur(noise, (0, 0), 2.0)


def ideal_bev(calibration, image_from_ground, texture, supersample=4) -> np.ndarray:
    """The BEV straight from the texture: each BEV pixel the mean of supersample^2 texture
    samples over its footprint on the road (no camera in between)."""
    width, height = calibration.bev_size
    texel_from_bev = texture.texel_from_ground @ np.linalg.inv(calibration.bev_from_image @ image_from_ground)
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    grid_x, grid_y = np.meshgrid(
        (np.arange(width)[:, None] + offsets).ravel(), (np.arange(height)[:, None] + offsets).ravel()
    )
    texel = geometry.apply_homography(texel_from_bev, np.stack([grid_x.ravel(), grid_y.ravel()], 1)).astype(np.float32)
    samples = cv2.remap(
        texture.image, texel[:, 0].reshape(grid_x.shape), texel[:, 1].reshape(grid_x.shape), cv2.INTER_LINEAR
    )
    return cv2.resize(samples, (width, height), interpolation=cv2.INTER_AREA)


def test_plain_warp_matches_warp_perspective_within_one_grey_level():
    calibration = load_calibration(DEFAULT_CAMERA)
    frame = smooth_frame()
    reference = cv2.warpPerspective(frame, calibration.bev_from_image, calibration.bev_size, flags=cv2.INTER_LINEAR)
    ours = BevWarp(calibration)
    assert np.abs(ours.warp(frame).astype(int) - reference).max() <= 1
    # Through the lens model, on a lens that barely distorts.
    barely = dataclasses.replace(calibration, distortion_coefficients=np.array([1e-12, 0, 0, 0, 0]))
    tables = BevWarp(barely)
    assert np.abs(tables.warp(frame).astype(int) - reference).max() <= 1


def random_convex_quad(rng: np.random.Generator, image_size=(640, 480)) -> np.ndarray:
    """Corners TL, TR, BR, BL of a random convex quadrilateral inside the image (one
    corner per quadrant around a random centre, redrawn until convex and not too thin)."""
    width, height = image_size
    while True:
        centre = rng.uniform([0.3 * width, 0.3 * height], [0.7 * width, 0.7 * height])
        # Angles (image y down): TL around 225 deg, TR 315, BR 45, BL 135.
        angles = np.radians([225, 315, 45, 135] + rng.uniform(-35, 35, 4))
        radius = rng.uniform(0.15, 0.3, 4) * min(width, height)
        points = centre + np.stack([radius * np.cos(angles), radius * np.sin(angles)], 1)
        edges = np.roll(points, -1, 0) - points
        turns = edges[:, 0] * np.roll(edges, -1, 0)[:, 1] - edges[:, 1] * np.roll(edges, -1, 0)[:, 0]
        if np.all(turns > 0.05 * np.linalg.norm(edges, axis=1) * np.roll(np.linalg.norm(edges, axis=1), -1)):
            return points


@pytest.mark.parametrize("seed", range(5))
def test_warp_matches_warp_perspective_for_random_quads(seed):
    rng = np.random.default_rng(seed)
    calibration = calibration_from_points((640, 480), random_convex_quad(rng), (96, 80))
    frame = smooth_frame((640, 480), seed)
    reference = cv2.warpPerspective(frame, calibration.bev_from_image, calibration.bev_size, flags=cv2.INTER_LINEAR)
    assert np.abs(BevWarp(calibration).warp(frame).astype(int) - reference).max() <= 1
    barely = dataclasses.replace(
        calibration,
        camera_matrix=np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]),
        distortion_model="plumb_bob",
        distortion_coefficients=np.array([1e-12, 0, 0, 0, 0]),
    )
    assert np.abs(BevWarp(barely).warp(frame).astype(int) - reference).max() <= 1


def test_warp_writes_into_the_given_buffer():
    calibration = load_calibration(DEFAULT_CAMERA)
    warp = BevWarp(calibration)
    out = np.zeros((324, 324, 3), np.uint8)
    result = warp.warp(smooth_frame(), out=out)
    assert result is out and out.any()
    with pytest.raises(ValueError, match="324x324x3 uint8"):
        warp.warp(smooth_frame(), out=np.zeros((324, 324), np.uint8))


def test_frame_of_another_size_is_refused_with_one_line():
    warp = BevWarp(load_calibration(DEFAULT_CAMERA))
    with pytest.raises(FrameError) as error:
        warp.warp(np.zeros((1080, 1920, 3), np.uint8))
    message = str(error.value)
    assert "\n" not in message and "1920x1080" in message and "1920x1024" in message


@pytest.mark.parametrize(
    "frame",
    [np.zeros((1024, 1920), np.uint8), np.zeros((1024, 1920, 4), np.uint8), np.zeros((1024, 1920, 3), np.float32)],
)
def test_frame_that_is_not_bgr_uint8_is_refused(frame):
    with pytest.raises(FrameError, match="H x W x 3 uint8"):
        BevWarp(load_calibration(DEFAULT_CAMERA)).warp(frame)


# The round trip below renders a smooth road texture (no per-texel grain) into a camera
# frame and warps it back. What remains is the camera's own sampling: at the far edge one
# frame row (of the half-size frame used here) spans about 0.2 m of road while a BEV row
# spans 0.034 m, so the BEV is blurrier there than the texture, plus two bilinear
# interpolations. That measures 36.8 dB (rectified) and 37.7 dB (raw, distorted). A
# calibration 0.25 deg off in pitch measures 13 dB, 10 cm off sideways 17 dB, and
# ignoring the lens distortion 24 dB, so 33 dB tells a right warp from a slightly
# wrong one with a margin on both sides.
ROUND_TRIP_PSNR_DB = 33.0


@pytest.mark.parametrize("camera", [RECTIFIED, RAW], ids=["rectified", "distorted"])
@pytest.mark.slow
def test_rendered_texture_warps_back_to_the_texture(camera):
    calibration = calibration_from_ground(camera, HEIGHT, 6.5, 17.5, 2.0, 2.0).scaled(2)
    image_from_ground = geometry.image_from_ground(calibration.camera_matrix, HEIGHT)
    texture = road_texture(seed=1, grain=0.0)
    frame = draw_ground_frame(
        calibration.image_size,
        image_from_ground,
        texture,
        calibration.camera_matrix,
        calibration.distortion_coefficients,
    )
    expected = ideal_bev(calibration, image_from_ground, texture)
    assert psnr(BevWarp(calibration).warp(frame), expected) > ROUND_TRIP_PSNR_DB
    # The same frame through a calibration 10 cm off sideways falls far below the bound.
    shifted = calibration_from_ground(camera, HEIGHT, 6.5, 17.5, 2.1, 1.9).scaled(2)
    assert psnr(BevWarp(shifted).warp(frame), expected) < ROUND_TRIP_PSNR_DB - 10
    if camera is RAW:
        undistorted_only = dataclasses.replace(calibration, distortion_coefficients=np.zeros(5))
        assert psnr(BevWarp(undistorted_only).warp(frame), expected) < ROUND_TRIP_PSNR_DB - 5


@pytest.mark.slow
def test_antialiased_warp_is_closer_to_the_area_average_on_fine_texture():
    # Half-size frame and half-size BEV: the ROI shrinks as much as the full-size one.
    full = calibration_from_ground(RECTIFIED, HEIGHT, 6.5, 17.5, 2.0, 2.0)
    half = full.scaled(2)
    calibration = calibration_from_points(half.image_size, half.roi_image_points, (162, 162))
    assert supersampling_for(calibration) == (2, 2)
    frame = draw_ground_frame(
        calibration.image_size,
        geometry.image_from_ground(half.camera_matrix, HEIGHT),
        road_texture(seed=2),
        supersample=3,
    )
    # Reference: 16x16 samples per BEV pixel, box-averaged = the area average of the frame.
    reference = BevWarp(calibration, antialias=True, supersample=(16, 16)).warp(frame)
    plain = psnr(BevWarp(calibration).warp(frame), reference)
    antialiased = psnr(BevWarp(calibration, antialias=True).warp(frame), reference)
    # The remap-table path gives the same anti-aliased BEV (within fixed-point rounding).
    barely = dataclasses.replace(
        half,
        roi_image_points=calibration.roi_image_points,
        bev_from_image=calibration.bev_from_image,
        bev_size=calibration.bev_size,
        distortion_model="plumb_bob",
        distortion_coefficients=np.array([1e-12, 0, 0, 0, 0]),
    )
    with_tables = BevWarp(barely, antialias=True).warp(frame)
    assert np.abs(with_tables.astype(int) - BevWarp(calibration, antialias=True).warp(frame)).max() <= 2
    # Measured: plain 40.4 dB, anti-aliased 52.2 dB.
    assert antialiased > plain + 6.0
    assert antialiased > 48.0


@pytest.mark.slow
def test_reduced_decoding_with_the_scaled_calibration_gives_the_same_bev():
    calibration = calibration_from_ground(RECTIFIED, HEIGHT, 6.5, 17.5, 2.0, 2.0)
    frame = draw_ground_frame(
        calibration.image_size, geometry.image_from_ground(RECTIFIED.camera_matrix, HEIGHT), road_texture(3)
    )
    jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 95])[1]
    full = BevWarp(calibration, antialias=True).warp(cv2.imdecode(jpeg, cv2.IMREAD_COLOR))
    reduced_frame = cv2.imdecode(jpeg, cv2.IMREAD_REDUCED_COLOR_2)
    reduced = BevWarp(calibration.scaled(2)).warp(reduced_frame)
    # Without the half-pixel offset of reduced decoding the BEV would sit 0.25 px off.
    naive = dataclasses.replace(calibration.scaled(2))
    half = np.diag([0.5, 0.5, 1.0])
    naive.bev_from_image = calibration.bev_from_image @ np.linalg.inv(half)
    naive.roi_image_points = geometry.apply_homography(half, calibration.roi_image_points)
    # Measured: 35.2 dB with the offset, 31.8 dB without.
    assert psnr(reduced, full) > 33.0  # JPEG's reduced IDCT is not an exact box filter
    assert psnr(reduced, full) > psnr(BevWarp(naive).warp(reduced_frame), full) + 2.0


def test_supersample_must_be_small_integers():
    with pytest.raises(ValueError, match="supersample"):
        BevWarp(load_calibration(DEFAULT_CAMERA), antialias=True, supersample=(0, 2))
