"""Ground-plane and image geometry: pure numpy, no OpenCV.

Frames:
- ground: ISO 8855 vehicle axes, metres; x forward, y left, z up, origin on the road
  surface straight below the camera. Points on the road are (x, y) with z = 0.
- camera: OpenCV camera axes; x right, y down, z along the optical axis.
- image: undistorted image pixels (u right, v down), pixel centres at integers.
- bev: bird's-eye-view pixels of the warp output, pixel centres at integers.

Matrices are named `<to>_from_<from>`, so a chain reads right to left:
`bev_from_image @ image_from_ground` maps ground metres to BEV pixels.
"""

from __future__ import annotations

import numpy as np

# Camera axes expressed in the camera's own ISO-style body axes (x forward, y left, z up):
# camera x (right) = -body y, camera y (down) = -body z, camera z (optical axis) = body x.
CAMERA_FROM_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def apply_homography(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map Nx2 points through a 3x3 homography; returns Nx2 float64."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    homogeneous = np.hstack([points, np.ones((len(points), 1))]) @ np.asarray(matrix, dtype=np.float64).T
    mapped: np.ndarray = homogeneous[:, :2] / homogeneous[:, 2:3]
    return mapped


def homogeneous_scale(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The third homogeneous coordinate of each mapped point (N,).

    For `image_from_ground` built here (camera matrix bottom row 0, 0, 1) this is the
    point's depth along the optical axis in metres: <= 0 means at or behind the horizon.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    scale: np.ndarray = np.hstack([points, np.ones((len(points), 1))]) @ np.asarray(matrix, dtype=np.float64)[2]
    return scale


def rotation_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ground_from_body(pitch_deg: float = 0.0, roll_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """Rotation of the camera body axes in the ground frame (yaw, then pitch, then roll).

    All three are right-handed rotations about ISO 8855 axes, which gives the calibration
    file's signs: positive pitch (about y, left) turns the optical axis down to the road,
    positive yaw (about z, up) turns it left, positive roll (about x, forward) lowers the
    camera's right side.
    """
    rotation: np.ndarray = (
        rotation_z(np.radians(yaw_deg)) @ rotation_y(np.radians(pitch_deg)) @ rotation_x(np.radians(roll_deg))
    )
    return rotation


def image_from_ground(
    camera_matrix: np.ndarray,
    height_m: float,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
    yaw_deg: float = 0.0,
) -> np.ndarray:
    """Homography from road-plane metres (x forward, y left) to undistorted image pixels.

    The camera sits `height_m` above the ground origin. A road point (x, y, 0) relative to
    the camera is (x, y, -height_m) = ground_offset @ (x, y, 1).
    """
    if not height_m > 0:
        raise ValueError(f"camera height must be above the road (> 0 m), got {height_m}")
    camera_from_ground = CAMERA_FROM_BODY @ ground_from_body(pitch_deg, roll_deg, yaw_deg).T
    ground_offset = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -float(height_m)]])
    # Not rescaled: the third homogeneous coordinate stays the depth in metres (its sign
    # tells road points in front of the camera from those beyond the horizon).
    matrix: np.ndarray = np.asarray(camera_matrix, dtype=np.float64) @ camera_from_ground @ ground_offset
    return matrix


def ground_from_image(
    camera_matrix: np.ndarray, height_m: float, pitch_deg: float = 0.0, roll_deg: float = 0.0, yaw_deg: float = 0.0
) -> np.ndarray:
    """Inverse of `image_from_ground`: undistorted image pixels to road-plane metres."""
    return np.linalg.inv(image_from_ground(camera_matrix, height_m, pitch_deg, roll_deg, yaw_deg))


def ground_roi_points(near: float, far: float, left: float, right: float) -> np.ndarray:
    """Ground ROI corners in metres, in the order TL, TR, BR, BL (far-left, far-right,
    near-right, near-left); y is positive to the left."""
    return np.array([[far, left], [far, -right], [near, -right], [near, left]], dtype=np.float64)


def bev_corner_points(bev_size: tuple[int, int]) -> np.ndarray:
    """Centres of the BEV corner pixels, TL, TR, BR, BL, for bev_size = (width, height)."""
    width, height = bev_size
    return np.array([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], dtype=np.float64)


def homography_from_points(source_points: np.ndarray, target_points: np.ndarray) -> np.ndarray:
    """The 3x3 homography (bottom-right 1) mapping four source points onto four targets.

    Solves the 8x8 direct linear system in normalised coordinates (for conditioning).
    """
    source = np.asarray(source_points, dtype=np.float64).reshape(4, 2)
    target = np.asarray(target_points, dtype=np.float64).reshape(4, 2)
    source_norm, normalised_from_source = _normalise(source)
    target_norm, normalised_from_target = _normalise(target)
    system = np.zeros((8, 8))
    rhs = np.zeros(8)
    for i, ((x, y), (u, v)) in enumerate(zip(source_norm, target_norm)):
        system[2 * i] = [x, y, 1, 0, 0, 0, -u * x, -u * y]
        system[2 * i + 1] = [0, 0, 0, x, y, 1, -v * x, -v * y]
        rhs[2 * i], rhs[2 * i + 1] = u, v
    solution = np.linalg.solve(system, rhs)
    normalised_matrix = np.append(solution, 1.0).reshape(3, 3)
    matrix = np.linalg.inv(normalised_from_target) @ normalised_matrix @ normalised_from_source
    target_from_source: np.ndarray = matrix / matrix[2, 2]
    return target_from_source


def bev_from_image_points(roi_image_points: np.ndarray, bev_size: tuple[int, int]) -> np.ndarray:
    """Homography mapping the ROI corners TL, TR, BR, BL (undistorted image pixels) to the
    BEV corner pixel centres (0, 0), (W-1, 0), (W-1, H-1), (0, H-1)."""
    return homography_from_points(roi_image_points, bev_corner_points(bev_size))


def _normalise(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shift to the centroid and scale to mean distance sqrt(2) (Hartley normalisation)."""
    centre = points.mean(axis=0)
    spread = np.sqrt(((points - centre) ** 2).sum(axis=1)).mean()
    scale = np.sqrt(2.0) / spread if spread > 0 else 1.0
    normalised_from_points = np.array([[scale, 0, -scale * centre[0]], [0, scale, -scale * centre[1]], [0, 0, 1.0]])
    return (points - centre) * scale, normalised_from_points
