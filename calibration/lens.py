"""Lens distortion between undistorted image pixels and the camera's raw frame pixels.

"Undistorted image pixels" are the pinhole projection with the calibration's
camera_matrix; the raw frame is what the camera delivers. OpenCV's distortion models
cover ROS `plumb_bob` (k1, k2, p1, p2, k3) and `rational_polynomial` (k1 ... k6).
"""

from __future__ import annotations

import cv2
import numpy as np

# ROS distortion_model name -> number of coefficients it carries.
DISTORTION_MODELS = {"plumb_bob": 5, "rational_polynomial": 8}


def has_distortion(distortion_coefficients: np.ndarray | None) -> bool:
    return distortion_coefficients is not None and bool(np.any(np.asarray(distortion_coefficients) != 0))


def frame_from_image_points(
    camera_matrix: np.ndarray, distortion_coefficients: np.ndarray | None, image_points: np.ndarray
) -> np.ndarray:
    """Undistorted image pixels (Nx2) -> raw frame pixels (Nx2), float64."""
    image_points = np.array(image_points, dtype=np.float64).reshape(-1, 2)  # a copy, never the caller's array
    if not has_distortion(distortion_coefficients):
        return image_points
    # Back to normalised camera rays at depth 1, then through OpenCV's forward model.
    camera_matrix = np.asarray(camera_matrix, dtype=np.float64)
    rays = np.hstack([image_points, np.ones((len(image_points), 1))]) @ np.linalg.inv(camera_matrix).T
    frame_points, _ = cv2.projectPoints(
        rays.reshape(-1, 1, 3),
        np.zeros(3),
        np.zeros(3),
        camera_matrix,
        np.asarray(distortion_coefficients, dtype=np.float64),
    )
    return frame_points.reshape(-1, 2)


def image_from_frame_points(
    camera_matrix: np.ndarray, distortion_coefficients: np.ndarray | None, frame_points: np.ndarray
) -> np.ndarray:
    """Raw frame pixels (Nx2) -> undistorted image pixels (Nx2), float64 (iterative inverse)."""
    points: np.ndarray = np.array(frame_points, dtype=np.float64).reshape(-1, 2)  # a copy, never the caller's array
    if has_distortion(distortion_coefficients):
        camera_matrix = np.asarray(camera_matrix, dtype=np.float64)
        # The default 5 iterations leave visible errors with strong distortion: iterate to convergence.
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
        distortion = np.asarray(distortion_coefficients, dtype=np.float64)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4 names the overload that takes criteria so
            points = cv2.undistortPointsIter(
                points.reshape(-1, 1, 2), camera_matrix, distortion, None, camera_matrix, criteria
            ).reshape(-1, 2)
        else:  # OpenCV 5
            points = cv2.undistortPoints(
                points.reshape(-1, 1, 2), camera_matrix, distortion, R=None, P=camera_matrix, criteria=criteria
            ).reshape(-1, 2)
    return points
