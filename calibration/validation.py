"""Validation of a parsed calibration's geometry: the ROI, the homography and the ground.

Shared by reading (every loaded file is validated) and writing (nothing invalid is
saved) and by the calibration tools that build one; raises CalibrationError with one
line naming the file, the key and what was expected.
"""

from __future__ import annotations

import numpy as np

from siwnet.calibration import geometry
from siwnet.calibration.calibration import Calibration, CalibrationError
from siwnet.calibration.wheel_tracks import check_wheel_tracks

# ROI corners must map onto the BEV corner pixel centres this closely.
HOMOGRAPHY_TOLERANCE_PX = 1e-6
# Stored ROI points must match ground_roi_m + mount projected through camera_matrix.
GROUND_TOLERANCE_PX = 1e-3
# Condition number of bev_from_image in coordinates normalised to about [-1, 1]; a usable
# ROI is far below (the SeeingThroughFog example is about 30).
MAX_CONDITION = 1e6


def validate(calibration: Calibration, source: str = "calibration") -> None:
    """Check the geometry of a parsed calibration; raises CalibrationError (one line)."""
    width, height = calibration.image_size
    points = np.asarray(calibration.roi_image_points, dtype=np.float64)
    if points.shape != (4, 2) or not np.all(np.isfinite(points)):
        raise CalibrationError(f"{source}: siwnet.roi_image_points: expected four finite [x, y] points")
    for name, point in zip(("TL", "TR", "BR", "BL"), points):
        if not (-0.5 <= point[0] <= width - 0.5 and -0.5 <= point[1] <= height - 0.5):
            raise CalibrationError(
                f"{source}: siwnet.roi_image_points: {name} ({point[0]:g}, {point[1]:g}) lies outside the "
                f"{width}x{height} image; expected points inside it"
            )
    _check_quadrilateral(points, source)
    _check_homography(calibration, source)
    if calibration.has_distortion:
        _check_roi_in_frame(calibration, source)
    _check_ground(calibration, source)
    check_wheel_tracks(calibration, source)


def _check_quadrilateral(points: np.ndarray, source: str) -> None:
    key = f"{source}: siwnet.roi_image_points"
    edges = np.roll(points, -1, axis=0) - points
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    lengths = np.linalg.norm(edges, axis=1)
    # Turn (cross product) relative to the two edges it joins: sin of the corner's angle.
    sines = turns / np.maximum(lengths * np.roll(lengths, -1), 1e-300)
    area = 0.5 * abs(np.dot(points[:, 0], np.roll(points[:, 1], -1)) - np.dot(points[:, 1], np.roll(points[:, 0], -1)))
    if lengths.min() < 1.0 or area < 1.0 or np.abs(sines).min() < 1e-3:
        raise CalibrationError(
            f"{key}: the ROI is degenerate (coincident or collinear corners, area {area:.3g} px^2); "
            "expected four distinct corners of a convex quadrilateral"
        )
    if _segments_cross(points[0], points[1], points[2], points[3]) or _segments_cross(
        points[1], points[2], points[3], points[0]
    ):
        raise CalibrationError(
            f"{key}: the ROI is self-intersecting; expected the corners in the order TL, TR, BR, BL "
            "(far-left, far-right, near-right, near-left)"
        )
    if np.all(turns < 0):
        raise CalibrationError(
            f"{key}: the corners run anticlockwise on the image; expected TL, TR, BR, BL "
            "(far-left, far-right, near-right, near-left), clockwise"
        )
    if not np.all(turns > 0):
        raise CalibrationError(f"{key}: the ROI is not convex; expected a convex quadrilateral TL, TR, BR, BL")


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    def side(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    return side(a, b, c) * side(a, b, d) < 0 and side(c, d, a) * side(c, d, b) < 0


def _check_homography(calibration: Calibration, source: str) -> None:
    key = f"{source}: siwnet.bev_from_image"
    matrix = np.asarray(calibration.bev_from_image, dtype=np.float64)
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        raise CalibrationError(f"{key}: expected a finite 3x3 matrix")
    normalised = _normalised_homography(matrix, calibration.image_size, calibration.bev_size)
    singular_values = np.linalg.svd(normalised, compute_uv=False) if np.any(normalised) else np.zeros(3)
    if singular_values[-1] <= 1e-12 * singular_values[0] or not singular_values[0] > 0:
        raise CalibrationError(
            f"{key}: the homography is singular; recompute it with `siwnet calibrate points` or `ground`"
        )
    condition = singular_values[0] / singular_values[-1]
    if condition > MAX_CONDITION:
        raise CalibrationError(
            f"{key}: the homography is badly conditioned (condition number {condition:.3g} > {MAX_CONDITION:g}); "
            "recompute it with `siwnet calibrate points` or `ground`"
        )
    points = calibration.roi_image_points
    scale = geometry.homogeneous_scale(matrix, points)
    if not (np.all(scale > 0) or np.all(scale < 0)):
        raise CalibrationError(f"{key}: the ROI straddles the homography's horizon; recompute the homography")
    corners = geometry.bev_corner_points(calibration.bev_size)
    error = np.abs(geometry.apply_homography(matrix, points) - corners).max()
    if not error <= HOMOGRAPHY_TOLERANCE_PX:
        raise CalibrationError(
            f"{key}: does not map roi_image_points onto the BEV corner pixels (off by {error:.3g} px, "
            f"tolerance {HOMOGRAPHY_TOLERANCE_PX:g}); recompute it with `siwnet calibrate points`"
        )


def _normalised_homography(matrix: np.ndarray, image_size: tuple[int, int], bev_size: tuple[int, int]) -> np.ndarray:
    """bev_from_image in coordinates scaled to about [-1, 1] on both sides, so that its
    condition number says something about the mapping rather than about pixel units."""

    def unit_from_pixels(size: tuple[int, int]) -> np.ndarray:
        w, h = size
        scale = 2.0 / max(w, h)
        return np.array([[scale, 0, -scale * (w - 1) / 2], [0, scale, -scale * (h - 1) / 2], [0, 0, 1]])

    normalised: np.ndarray = unit_from_pixels(bev_size) @ matrix @ np.linalg.inv(unit_from_pixels(image_size))
    largest = np.abs(normalised).max()
    return normalised / largest if largest > 0 else normalised


def _check_roi_in_frame(calibration: Calibration, source: str) -> None:
    """With distortion, the ROI's outline must also lie inside the raw frame."""
    width, height = calibration.bev_size
    steps = np.linspace(0.0, 1.0, 33)
    outline = np.concatenate(
        [
            np.stack([steps * (width - 1), np.zeros_like(steps)], 1),
            np.stack([np.full_like(steps, width - 1), steps * (height - 1)], 1),
            np.stack([(1 - steps) * (width - 1), np.full_like(steps, height - 1)], 1),
            np.stack([np.zeros_like(steps), (1 - steps) * (height - 1)], 1),
        ]
    )
    frame_points = calibration.frame_from_bev_points(outline)
    w, h = calibration.image_size
    inside = (frame_points[:, 0] >= -0.5) & (frame_points[:, 0] <= w - 0.5)
    inside &= (frame_points[:, 1] >= -0.5) & (frame_points[:, 1] <= h - 0.5)
    if not np.all(inside):
        x, y = frame_points[np.argmin(inside)]
        raise CalibrationError(
            f"{source}: siwnet.roi_image_points: through the lens distortion the ROI reaches ({x:.1f}, {y:.1f}), "
            f"outside the {w}x{h} frame; expected an ROI inside the frame"
        )


def _check_ground(calibration: Calibration, source: str) -> None:
    roi, mount = calibration.ground_roi_m, calibration.mount
    if roi is not None and not (roi["near"] > 0 and roi["far"] > roi["near"] and roi["left"] + roi["right"] > 0):
        raise CalibrationError(
            f"{source}: siwnet.ground_roi_m: {roi}; expected 0 < near < far and left + right > 0 (metres)"
        )
    if mount is not None:
        if not mount["height_m"] > 0:
            raise CalibrationError(
                f"{source}: siwnet.mount.height_m: {mount['height_m']}; "
                "expected the camera height above the road (> 0 m)"
            )
        for key in ("pitch_deg", "roll_deg", "yaw_deg"):
            if not abs(mount[key]) < 90:
                raise CalibrationError(
                    f"{source}: siwnet.mount.{key}: {mount[key]}; expected an angle between -90 and 90 degrees"
                )
    if roi is None or mount is None or calibration.camera_matrix is None:
        return
    image_from_ground = geometry.image_from_ground(
        calibration.camera_matrix, mount["height_m"], mount["pitch_deg"], mount["roll_deg"], mount["yaw_deg"]
    )
    expected = geometry.apply_homography(image_from_ground, geometry.ground_roi_points(**roi))
    error = np.abs(expected - calibration.roi_image_points).max()
    if not error <= GROUND_TOLERANCE_PX:
        raise CalibrationError(
            f"{source}: siwnet.roi_image_points: differ by {error:.3g} px from ground_roi_m seen through mount and "
            "camera_matrix; regenerate with `siwnet calibrate ground` or remove ground_roi_m and mount"
        )
