"""The camera that draws a synthetic scene, built once from a calibration.

Everything here depends only on the camera: the ground-plane homography
(`siwnet.calibration.geometry.image_from_ground`, the same geometry the calibration
uses), the texture grids it views, the horizon, per-texel view terms, the lens
distortion map, and where each BEV pixel lies on the ground (to read labels off the ROI).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from siwnet.calibration import geometry, lens
from siwnet.calibration.calibration import Calibration
from siwnet.synth import SynthError
from siwnet.synth.ground import GroundGrid

# Texel size of the detailed road texture (metres along x, across y): half the BEV's own
# sampling of the paper's 11 m x 4 m ROI (3.4 cm x 1.2 cm), which keeps a frame's
# texture near half a million texels.
NEAR_TEXEL = (0.05, 0.025)
NEAR_LATERAL_M = 7.5
NEAR_FAR_M = 50.0
# The coarse layer beyond carries the road and roadside into the haze at the horizon.
FAR_TEXEL = (3.0, 0.4)
FAR_LATERAL_M = 80.0
FAR_FAR_M = 1500.0
WATER_REFLECTANCE = 0.02  # Fresnel reflectance of water at normal incidence


def scaled_calibration(calibration: Calibration, width: int, height: int) -> Calibration:
    """The calibration of the same camera delivering width x height frames (resampled).

    Pixel centres stay centres: full-size pixel p maps to (p + 0.5) * s - 0.5.
    """
    if (width, height) == calibration.image_size:
        return dataclasses.replace(calibration)
    sx, sy = width / calibration.image_width, height / calibration.image_height
    scaled_from_image = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    bev_from_scaled = calibration.bev_from_image @ np.linalg.inv(scaled_from_image)
    return dataclasses.replace(
        calibration,
        image_width=int(width),
        image_height=int(height),
        camera_matrix=None if calibration.camera_matrix is None else scaled_from_image @ calibration.camera_matrix,
        roi_image_points=geometry.apply_homography(scaled_from_image, calibration.roi_image_points),
        bev_from_image=bev_from_scaled / bev_from_scaled[2, 2],
        extra={},
    )


class CameraView:
    """A calibrated camera ready to draw: call once per data set, reuse for every frame."""

    def __init__(self, calibration: Calibration, source: str = "calibration"):
        if calibration.camera_matrix is None or calibration.mount is None:
            missing = " and ".join(
                name
                for name, value in (("camera_matrix", calibration.camera_matrix), ("mount", calibration.mount))
                if value is None
            )
            raise SynthError(
                f"{source}: no {missing}; drawing needs the camera's intrinsics and mount "
                "(make the file with `siwnet calibrate ground`)"
            )
        self.calibration = calibration
        self.width, self.height = calibration.image_size
        self.camera_matrix = np.asarray(calibration.camera_matrix, dtype=np.float64)
        mount = calibration.mount
        self.height_m = float(mount["height_m"])
        angles = (
            float(mount.get("pitch_deg", 0.0)),
            float(mount.get("roll_deg", 0.0)),
            float(mount.get("yaw_deg", 0.0)),
        )
        self.image_from_ground = geometry.image_from_ground(self.camera_matrix, self.height_m, *angles)
        self.ground_from_image = np.linalg.inv(self.image_from_ground)
        self.camera_from_ground = geometry.CAMERA_FROM_BODY @ geometry.ground_from_body(*angles).T

        near = self._nearest_visible_ground(source)
        lateral = max(NEAR_LATERAL_M, self._roi_lateral_extent() + 2.0)
        far = max(NEAR_FAR_M, self._roi_far_extent() + 10.0)
        self.grid = GroundGrid(near, far, lateral, -lateral, *NEAR_TEXEL)
        self.far_grid = GroundGrid(near, FAR_FAR_M, FAR_LATERAL_M, -FAR_LATERAL_M, *FAR_TEXEL)
        self.image_from_texture = self.image_from_ground @ self.grid.ground_from_texture
        self.image_from_far_texture = self.image_from_ground @ self.far_grid.ground_from_texture

        x, y = self.grid.x, self.grid.y
        self.distance = np.sqrt(x * x + y * y).astype(np.float32)
        self.far_distance = np.sqrt(self.far_grid.x**2 + self.far_grid.y**2).astype(np.float32)
        # Water's mirror reflectance rises steeply towards grazing view angles (Schlick).
        cos_view = self.height_m / np.sqrt(self.distance**2 + self.height_m**2)
        self.fresnel = (WATER_REFLECTANCE + (1 - WATER_REFLECTANCE) * (1 - cos_view) ** 5).astype(np.float32)

        self.horizon_rows = self._horizon_rows()
        self.frame_map = self._distortion_map()
        self._bev_sampling()

    # ----------------------------------------------------------------- projection

    def project(self, points_ground: np.ndarray) -> np.ndarray:
        """3-D ground-frame points (Nx3, metres, z up) to undistorted image pixels (Nx2)."""
        points = np.asarray(points_ground, dtype=np.float64).reshape(-1, 3) - np.array([0.0, 0.0, self.height_m])
        camera = points @ self.camera_from_ground.T
        pixels = camera @ self.camera_matrix.T
        return pixels[:, :2] / pixels[:, 2:3]

    def depth(self, points_ground: np.ndarray) -> np.ndarray:
        """Depth along the optical axis of 3-D ground-frame points (N,)."""
        points = np.asarray(points_ground, dtype=np.float64).reshape(-1, 3) - np.array([0.0, 0.0, self.height_m])
        return (points @ self.camera_from_ground.T)[:, 2]

    # ------------------------------------------------------------------ set-up

    def _nearest_visible_ground(self, source: str) -> float:
        """Distance of the nearest road visible along the image's bottom row, less a margin."""
        columns = np.linspace(0, self.width - 1, 33)
        bottom = np.stack([columns, np.full_like(columns, self.height - 1)], axis=1)
        scale = geometry.homogeneous_scale(self.ground_from_image, bottom)
        ground = geometry.apply_homography(self.ground_from_image, bottom)
        ahead = ground[(scale > 0) & (ground[:, 0] > 0), 0]
        if ahead.size == 0:
            raise SynthError(f"{source}: the image's bottom row shows no road ahead; check mount pitch_deg")
        return max(0.5, float(ahead.min()) - 0.5)

    def _roi_ground(self) -> np.ndarray:
        return geometry.apply_homography(self.ground_from_image, self.calibration.roi_image_points)

    def _roi_lateral_extent(self) -> float:
        return float(np.abs(self._roi_ground()[:, 1]).max())

    def _roi_far_extent(self) -> float:
        return float(self._roi_ground()[:, 0].max())

    def _horizon_rows(self) -> np.ndarray:
        """Row of the horizon (image of the ground plane's line at infinity) per column."""
        a, b, c = np.linalg.inv(self.image_from_ground)[2]
        columns = np.arange(self.width, dtype=np.float64)
        if abs(b) < 1e-12:
            return np.full(self.width, -1.0)
        return -(a * columns + c) / b

    def _distortion_map(self) -> tuple[np.ndarray, np.ndarray] | None:
        """For a lens that distorts: undistorted-image position of every raw frame pixel."""
        calibration = self.calibration
        if not calibration.has_distortion:
            return None
        if calibration.distortion_model not in lens.DISTORTION_MODELS:
            raise SynthError(f"distortion model {calibration.distortion_model!r} cannot be drawn")
        columns, rows = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
        frame_points = np.stack([columns.ravel(), rows.ravel()], axis=1)
        image_points = lens.image_from_frame_points(
            self.camera_matrix, calibration.distortion_coefficients, frame_points
        )
        image_points = image_points.reshape(self.height, self.width, 2).astype(np.float32)
        return image_points[..., 0].copy(), image_points[..., 1].copy()

    def _bev_sampling(self) -> None:
        """Ground position of every BEV pixel, and where it falls in the road texture."""
        width, height = self.calibration.bev_size
        columns, rows = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
        bev_points = np.stack([columns.ravel(), rows.ravel()], axis=1)
        ground_from_bev = self.ground_from_image @ np.linalg.inv(self.calibration.bev_from_image)
        ground = geometry.apply_homography(ground_from_bev, bev_points)
        texture = geometry.apply_homography(np.linalg.inv(self.grid.ground_from_texture), ground)
        self.bev_size = (width, height)
        self.bev_ground_y = ground[:, 1].reshape(height, width).astype(np.float32)
        self.bev_ground_x = ground[:, 0].reshape(height, width).astype(np.float32)
        self.bev_texture_map = (
            texture[:, 0].reshape(height, width).astype(np.float32),
            texture[:, 1].reshape(height, width).astype(np.float32),
        )


def check_drawing_size(text: str) -> tuple[int, int]:
    """A drawing size WIDTHxHEIGHT in pixels."""
    try:
        width_text, height_text = text.lower().split("x")
        width, height = int(width_text), int(height_text)
    except ValueError:
        raise SynthError(f"size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 960x512") from None
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise SynthError(f"size {text!r}: width and height must be 16 ... 8192 pixels")
    return width, height
