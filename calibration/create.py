"""Making a calibration: from four image points, or from intrinsics, mount and a metric ROI."""

from __future__ import annotations

import numpy as np

from siwnet.calibration import geometry
from siwnet.calibration.calibration import (
    DEFAULT_BEV_SIZE,
    Calibration,
    CalibrationError,
    CameraInfo,
)
from siwnet.calibration.validation import validate

# A ground corner seen less than this far below the horizon is refused: the BEV would
# stretch a few image rows over most of its height (the paper's far edge, 17.5 m ahead of
# a camera 1.24 m up, is 4 degrees below).
MIN_DEPRESSION_DEG = 1.0


def calibration_from_points(
    image_size: tuple[int, int],
    roi_image_points: np.ndarray,
    bev_size: tuple[int, int] = DEFAULT_BEV_SIZE,
    camera_name: str = "camera",
    camera_info: CameraInfo | None = None,
    source: str = "the ROI points",
) -> Calibration:
    """Calibration whose ROI is four undistorted image points TL, TR, BR, BL; `source`
    names the input in error messages."""
    points = np.asarray(roi_image_points, dtype=np.float64).reshape(4, 2)
    width, height = image_size
    if camera_info is not None and (camera_info.image_width, camera_info.image_height) != (width, height):
        raise CalibrationError(
            f"image size {width}x{height} differs from the intrinsics' "
            f"{camera_info.image_width}x{camera_info.image_height}; expected the same camera"
        )
    calibration = Calibration(
        image_width=int(width),
        image_height=int(height),
        camera_name=camera_info.camera_name if camera_info is not None else camera_name,
        camera_matrix=None if camera_info is None else camera_info.camera_matrix,
        distortion_model=None if camera_info is None else camera_info.distortion_model,
        distortion_coefficients=None if camera_info is None else camera_info.distortion_coefficients,
        bev_size=(int(bev_size[0]), int(bev_size[1])),
        roi_image_points=points,
        bev_from_image=np.eye(3),
        extra={} if camera_info is None else dict(camera_info.extra),
    )
    # Shape problems read better than the homography's own failure, so check them first.
    try:
        calibration.bev_from_image = geometry.bev_from_image_points(points, calibration.bev_size)
    except np.linalg.LinAlgError:
        calibration.bev_from_image = np.zeros((3, 3))
    validate(calibration, source)
    return calibration


def calibration_from_ground(
    camera_info: CameraInfo,
    height_m: float,
    near: float,
    far: float,
    left: float,
    right: float,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
    yaw_deg: float = 0.0,
    bev_size: tuple[int, int] = DEFAULT_BEV_SIZE,
) -> Calibration:
    """Calibration whose ROI is a rectangle on a flat road: `near` to `far` metres ahead,
    `left` and `right` metres either side, seen from a camera `height_m` above the road."""
    values = {
        "camera height": height_m,
        "near": near,
        "far": far,
        "left": left,
        "right": right,
        "pitch": pitch_deg,
        "roll": roll_deg,
        "yaw": yaw_deg,
    }
    for name, value in values.items():
        if not np.isfinite(value):
            raise CalibrationError(f"{name} {value}: expected a finite number")
    if not height_m > 0:
        raise CalibrationError(f"camera height {height_m:g}: expected the camera height above the road in metres (> 0)")
    if not 0 < near < far:
        raise CalibrationError(f"near {near:g}, far {far:g}: expected 0 < near < far (metres ahead)")
    if not left + right > 0:
        raise CalibrationError(f"left {left:g}, right {right:g}: expected left + right > 0 (metres)")
    for name, angle in (("pitch", pitch_deg), ("roll", roll_deg), ("yaw", yaw_deg)):
        if not abs(angle) < 90:
            raise CalibrationError(f"{name} {angle:g}: expected an angle between -90 and 90 degrees")
    if camera_info.camera_matrix is None:
        raise CalibrationError("camera_matrix: missing; a ground calibration needs the camera's intrinsics")
    image_from_ground = geometry.image_from_ground(camera_info.camera_matrix, height_m, pitch_deg, roll_deg, yaw_deg)
    ground_points = geometry.ground_roi_points(near, far, left, right)
    depth = geometry.homogeneous_scale(image_from_ground, ground_points)
    # Angle of the line of sight below the horizontal; it does not depend on the rotation.
    depression_deg = np.degrees(np.arctan2(height_m, np.linalg.norm(ground_points, axis=1)))
    names = ("far-left", "far-right", "near-right", "near-left")
    for name, point, z, angle in zip(names, ground_points, depth, depression_deg):
        where = f"ROI corner {name} ({_place(point)})"
        if angle < MIN_DEPRESSION_DEG:
            raise CalibrationError(
                f"{where} is seen {angle:.2f} deg below the horizon, less than {MIN_DEPRESSION_DEG:g}: the ROI reaches "
                "the horizon; expected a nearer far edge or a higher camera"
            )
        if not z > 0:
            raise CalibrationError(f"{where} lies behind the camera; expected a smaller yaw or pitch, or another ROI")
    roi_image_points = geometry.apply_homography(image_from_ground, ground_points)
    width, height = camera_info.image_width, camera_info.image_height
    for name, point, (u, v) in zip(names, ground_points, roi_image_points):
        if not (-0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
            raise CalibrationError(
                f"ROI corner {name} ({_place(point)}) projects to ({u:.1f}, {v:.1f}), "
                f"outside the {width}x{height} image; expected a smaller ROI or another mount"
            )
    calibration = calibration_from_points(
        (width, height), roi_image_points, bev_size, camera_info=camera_info, source="ground ROI"
    )
    calibration.ground_roi_m = {"near": float(near), "far": float(far), "left": float(left), "right": float(right)}
    calibration.mount = {
        "height_m": float(height_m),
        "pitch_deg": float(pitch_deg),
        "roll_deg": float(roll_deg),
        "yaw_deg": float(yaw_deg),
    }
    validate(calibration, "ground ROI")
    return calibration


def _place(ground_point: np.ndarray) -> str:
    x, y = ground_point
    return f"{x:g} m ahead, {abs(y):g} m {'left' if y >= 0 else 'right'}"
