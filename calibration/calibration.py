"""The calibration of one camera as Python objects, and the constants shared by the modules
that read, check and write the calibration file.

Calibration (with CameraInfo, its intrinsics part) is what the rest of siwnet works with;
CalibrationError is the one error every calibration module raises. The file itself is
handled elsewhere in this package: reading.py parses it, validation.py checks its
geometry, writing.py saves it, sampling.py measures what the warp does with it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from siwnet.calibration import geometry, lens
from siwnet.model_contract import INPUT_SIZE

if TYPE_CHECKING:
    from siwnet.calibration.wheel_tracks import WheelTracks

FILE_VERSION = 1
DEFAULT_BEV_SIZE = (INPUT_SIZE, INPUT_SIZE)  # what the model takes
GROUND_ROI_KEYS = ("near", "far", "left", "right")
MOUNT_KEYS = ("height_m", "pitch_deg", "roll_deg", "yaw_deg")

# The JPEG decode reductions a frame may be decoded at (libjpeg's DCT scaling, OpenCV's
# IMREAD_REDUCED_*): the calibration can be scaled to each of them.
DECODE_REDUCTIONS = (1, 2, 4, 8)


class CalibrationError(ValueError):
    """A calibration (file) is unusable, or does not fit the model; str is one line: file, key, what was expected."""


class FrameError(ValueError):
    """A frame that cannot be used (unreadable, damaged, ambiguous, or not of the calibrated
    camera's size or format); str() is one line that says what to do about it."""


@dataclass(eq=False)
class CameraInfo:
    """The intrinsics part of a ROS camera_info file."""

    image_width: int
    image_height: int
    camera_name: str
    camera_matrix: np.ndarray | None
    distortion_model: str | None = None
    distortion_coefficients: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(eq=False)
class Calibration:
    image_width: int
    image_height: int
    camera_name: str
    camera_matrix: np.ndarray | None
    distortion_model: str | None
    distortion_coefficients: np.ndarray | None
    bev_size: tuple[int, int]  # width, height
    roi_image_points: np.ndarray  # 4x2, TL, TR, BR, BL in undistorted image pixels
    bev_from_image: np.ndarray  # 3x3
    ground_roi_m: dict[str, float] | None = None
    mount: dict[str, float] | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # other ROS camera_info keys, kept verbatim
    wheel_tracks: WheelTracks | None = None  # the left and right wheel paths (wheel_tracks.py)

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.image_width, self.image_height)

    @property
    def image_from_bev(self) -> np.ndarray:
        return np.linalg.inv(self.bev_from_image)

    @property
    def has_distortion(self) -> bool:
        return lens.has_distortion(self.distortion_coefficients)

    def frame_from_bev_points(self, bev_points: np.ndarray) -> np.ndarray:
        """BEV pixels (Nx2) -> raw frame pixels (Nx2), through the lens when it distorts."""
        image_points = geometry.apply_homography(self.image_from_bev, bev_points)
        if not self.has_distortion:
            return image_points
        assert self.camera_matrix is not None  # validation: distortion needs the camera matrix
        return lens.frame_from_image_points(self.camera_matrix, self.distortion_coefficients, image_points)

    def scaled(self, factor: int) -> Calibration:
        """This calibration for frames decoded at 1/factor (cv2.IMREAD_REDUCED_*_factor).

        The decoded frame is ceil(size / factor) pixels; its pixel i averages full-size
        pixels factor*i ... factor*i + factor - 1, so its centre sits at
        factor*i + (factor - 1)/2 in full-size pixels.
        """
        if factor not in DECODE_REDUCTIONS:
            raise CalibrationError(f"decode reduction {factor!r}: expected one of 1, 2, 4, 8")
        if factor == 1:
            return dataclasses.replace(self)
        offset = (factor - 1) / 2
        scaled_from_image = np.array([[1 / factor, 0, -offset / factor], [0, 1 / factor, -offset / factor], [0, 0, 1]])
        bev_from_scaled = self.bev_from_image @ np.linalg.inv(scaled_from_image)
        return dataclasses.replace(
            self,
            image_width=math.ceil(self.image_width / factor),
            image_height=math.ceil(self.image_height / factor),
            camera_matrix=None if self.camera_matrix is None else scaled_from_image @ self.camera_matrix,
            roi_image_points=geometry.apply_homography(scaled_from_image, self.roi_image_points),
            bev_from_image=bev_from_scaled / bev_from_scaled[2, 2],
            extra={},
        )
