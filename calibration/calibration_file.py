"""The per-camera calibration file (README: Calibration): load, validate, save, rescale.

The top-level keys are those of a ROS camera_info YAML, so such a file can be extended in
place with a `siwnet:` block. Loading validates everything and reports the first problem
as one line naming the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from siwnet.calibration import geometry, lens
from siwnet.calibration.safe_yaml import YamlFileError, load_yaml_file

FORMAT_VERSION = 1
DEFAULT_BEV_SIZE = (324, 324)
MAX_IMAGE_SIDE = 16384
MAX_BEV_SIDE = 4096
# ROI corners must map onto the BEV corner pixel centres this closely.
HOMOGRAPHY_TOLERANCE_PX = 1e-6
# Stored ROI points must match ground_roi_m + mount projected through camera_matrix.
GROUND_TOLERANCE_PX = 1e-3
# Condition number of bev_from_image in coordinates normalised to about [-1, 1]; a usable
# ROI is far below (the SeeingThroughFog example is about 30).
MAX_CONDITION = 1e6

ROS_KEYS = ("image_width", "image_height", "camera_name", "camera_matrix", "distortion_model", "distortion_coefficients")
# Other camera_info keys, kept verbatim so that a ROS file survives being extended.
ROS_EXTRA_KEYS = ("rectification_matrix", "projection_matrix", "binning_x", "binning_y", "roi")
SIWNET_KEYS = ("version", "bev_size", "roi_image_points", "bev_from_image", "ground_roi_m", "mount")
GROUND_ROI_KEYS = ("near", "far", "left", "right")
MOUNT_KEYS = ("height_m", "pitch_deg", "roll_deg", "yaw_deg")
# The JPEG decode reductions a frame may be decoded at (libjpeg's DCT scaling, OpenCV's
# IMREAD_REDUCED_*): the calibration can be scaled to each of them.
DECODE_REDUCTIONS = (1, 2, 4, 8)

HEADER = "# SIWNet camera calibration, format version 1 (ROS camera_info keys + siwnet block).\n"


class CalibrationError(ValueError):
    """A calibration (file) is unusable; str is one line: file, key, what was expected."""


@dataclass(eq=False)
class CameraInfo:
    """The intrinsics part of a ROS camera_info file."""

    image_width: int
    image_height: int
    camera_name: str
    camera_matrix: np.ndarray
    distortion_model: str | None = None
    distortion_coefficients: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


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
    ground_roi_m: dict | None = None
    mount: dict | None = None
    extra: dict = field(default_factory=dict)  # other ROS camera_info keys, kept verbatim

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


def sampling_at_edges(calibration: Calibration) -> tuple[float, float]:
    """Raw frame pixels per BEV pixel along the ROI's near (bottom) and far (top) edges.

    Above 1 the warp shrinks the frame there (aliasing risk); below 1 it magnifies it
    (the far edge of a long ROI: detail there is limited by the camera, not the BEV).
    """
    width, height = calibration.bev_size
    columns = np.arange(width, dtype=np.float64)

    def edge_length(row: float) -> float:
        frame_points = calibration.frame_from_bev_points(np.stack([columns, np.full(width, row)], axis=1))
        return float(np.linalg.norm(np.diff(frame_points, axis=0), axis=1).sum())

    return edge_length(height - 1) / (width - 1), edge_length(0) / (width - 1)


def sampling_across_edges(calibration: Calibration) -> tuple[float, float]:
    """Raw frame pixels per BEV pixel in the BEV's vertical direction at the near and far
    edges (the perspective squeezes depth far more than width)."""
    width, height = calibration.bev_size
    columns = np.arange(width, dtype=np.float64)

    def row_step(row: float, next_row: float) -> float:
        here = calibration.frame_from_bev_points(np.stack([columns, np.full(width, row)], axis=1))
        there = calibration.frame_from_bev_points(np.stack([columns, np.full(width, next_row)], axis=1))
        return float(np.linalg.norm(there - here, axis=1).mean() / abs(next_row - row))

    return row_step(height - 1, height - 2), row_step(0, 1)


def roi_area_px(calibration: Calibration) -> float:
    """Area of the ROI quadrilateral in undistorted image pixels (shoelace formula)."""
    x, y = calibration.roi_image_points[:, 0], calibration.roi_image_points[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


# ----------------------------------------------------------------------------- loading


def load_calibration(path: str | os.PathLike) -> Calibration:
    """Read and validate a calibration file; raises CalibrationError (one line)."""
    source = str(path)
    document = _read(path, source)
    if isinstance(document, dict) and "siwnet" not in document and "image_width" in document:
        raise CalibrationError(
            f"{source}: siwnet: missing; this looks like a plain camera_info file: "
            "make a calibration from it with `siwnet calibrate ground --intrinsics`"
        )
    calibration = calibration_from_mapping(document, source)
    validate(calibration, source)
    return calibration


def load_camera_info(path: str | os.PathLike) -> CameraInfo:
    """Read the intrinsics of a ROS camera_info YAML (a siwnet block, if any, is ignored)."""
    source = str(path)
    document = _read(path, source)
    _require_mapping(document, source, "the file", "a ROS camera_info mapping (image_width, image_height, camera_matrix, ...)")
    document = {key: value for key, value in document.items() if key != "siwnet"}
    info = _camera_info_from_mapping(document, source)
    if info.camera_matrix is None:
        raise CalibrationError(f"{source}: camera_matrix: missing; expected {{rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}}")
    return info


def _read(path, source: str):
    try:
        return load_yaml_file(path)
    except YamlFileError as error:
        raise CalibrationError(f"{source}: {error}") from None


def calibration_from_mapping(document, source: str = "calibration") -> Calibration:
    """Parse the plain data of a calibration file (types and shapes; see `validate`)."""
    _require_mapping(document, source, "the file", "a mapping with image_width, image_height and a siwnet block")
    siwnet = document.get("siwnet")
    info = _camera_info_from_mapping({k: v for k, v in document.items() if k != "siwnet"}, source)
    if siwnet is None:
        raise CalibrationError(f"{source}: siwnet: missing; expected the siwnet block (version, bev_size, roi_image_points, bev_from_image; see the README's Calibration section)")
    _require_mapping(siwnet, source, "siwnet", "a mapping with version, bev_size, roi_image_points, bev_from_image")
    _reject_unknown(siwnet, SIWNET_KEYS, source, "siwnet.")
    for key in ("version", "bev_size", "roi_image_points", "bev_from_image"):
        if key not in siwnet:
            raise CalibrationError(f"{source}: siwnet.{key}: missing; {_EXPECTED[key]}")
    version = siwnet["version"]
    if not _is_int(version) or version != FORMAT_VERSION:
        raise CalibrationError(f"{source}: siwnet.version: {version!r} is not supported; expected {FORMAT_VERSION}")
    bev_size = _int_pair(siwnet["bev_size"], source, "siwnet.bev_size", 2, MAX_BEV_SIDE)
    points = siwnet["roi_image_points"]
    if not (isinstance(points, list) and len(points) == 4):
        raise CalibrationError(f"{source}: siwnet.roi_image_points: {_describe(points)}; {_EXPECTED['roi_image_points']}")
    roi_image_points = np.array(
        [_number_list(point, 2, source, f"siwnet.roi_image_points[{i}]") for i, point in enumerate(points)]
    )
    bev_from_image = _matrix(siwnet["bev_from_image"], 3, 3, source, "siwnet.bev_from_image")
    ground_roi_m = _number_mapping(siwnet.get("ground_roi_m"), GROUND_ROI_KEYS, GROUND_ROI_KEYS, source, "siwnet.ground_roi_m")
    mount = _number_mapping(siwnet.get("mount"), MOUNT_KEYS, ("height_m",), source, "siwnet.mount")
    if mount is not None:
        mount = {key: mount.get(key, 0.0) for key in MOUNT_KEYS}
    return Calibration(
        image_width=info.image_width,
        image_height=info.image_height,
        camera_name=info.camera_name,
        camera_matrix=info.camera_matrix,
        distortion_model=info.distortion_model,
        distortion_coefficients=info.distortion_coefficients,
        bev_size=bev_size,
        roi_image_points=roi_image_points,
        bev_from_image=bev_from_image,
        ground_roi_m=ground_roi_m,
        mount=mount,
        extra=info.extra,
    )


def _camera_info_from_mapping(document: dict, source: str) -> CameraInfo:
    _reject_unknown(document, ROS_KEYS + ROS_EXTRA_KEYS, source, "")
    for key in ("image_width", "image_height"):
        if key not in document:
            raise CalibrationError(f"{source}: {key}: missing; expected the frame size in pixels (an integer)")
        value = document[key]
        if not _is_int(value) or not 1 <= value <= MAX_IMAGE_SIDE:
            raise CalibrationError(f"{source}: {key}: {value!r}; expected an integer from 1 to {MAX_IMAGE_SIDE}")
    camera_name = document.get("camera_name", "camera")
    if not isinstance(camera_name, str):
        raise CalibrationError(f"{source}: camera_name: {_describe(camera_name)}; expected a text")
    camera_matrix = None
    if document.get("camera_matrix") is not None:
        camera_matrix = _matrix(document["camera_matrix"], 3, 3, source, "camera_matrix")
        fx, skew, cx, zero_a, fy, cy, zero_b, zero_c, one = camera_matrix.ravel()
        if not (fx > 0 and fy > 0 and zero_a == 0 and zero_b == 0 and zero_c == 0 and one == 1):
            raise CalibrationError(
                f"{source}: camera_matrix: {camera_matrix.ravel().tolist()} is not a camera matrix; "
                "expected [fx, 0, cx, 0, fy, cy, 0, 0, 1] with fx, fy > 0"
            )
    model = document.get("distortion_model")
    coefficients = None
    if document.get("distortion_coefficients") is not None:
        if model is None:
            raise CalibrationError(f"{source}: distortion_model: missing; expected one of {', '.join(lens.DISTORTION_MODELS)}")
        if model not in lens.DISTORTION_MODELS:
            raise CalibrationError(
                f"{source}: distortion_model: {model!r} is not supported; expected one of {', '.join(lens.DISTORTION_MODELS)}"
            )
        count = lens.DISTORTION_MODELS[model]
        coefficients = _matrix(document["distortion_coefficients"], 1, count, source, "distortion_coefficients").ravel()
        if lens.has_distortion(coefficients) and camera_matrix is None:
            raise CalibrationError(f"{source}: camera_matrix: missing; distortion_coefficients need the camera matrix")
    elif model is not None and not isinstance(model, str):
        raise CalibrationError(f"{source}: distortion_model: {_describe(model)}; expected a model name")
    extra = {}
    for key in ROS_EXTRA_KEYS:
        if key in document:
            extra[key] = document[key]
    if extra.get("rectification_matrix") is not None:
        _matrix(extra["rectification_matrix"], 3, 3, source, "rectification_matrix")
    if extra.get("projection_matrix") is not None:
        _matrix(extra["projection_matrix"], 3, 4, source, "projection_matrix")
    return CameraInfo(
        image_width=document["image_width"],
        image_height=document["image_height"],
        camera_name=camera_name,
        camera_matrix=camera_matrix,
        distortion_model=model,
        distortion_coefficients=coefficients,
        extra=extra,
    )


_EXPECTED = {
    "version": f"expected {FORMAT_VERSION}",
    "bev_size": "expected [width, height] of the warp output, e.g. [324, 324]",
    "roi_image_points": "expected four [x, y] image points TL, TR, BR, BL",
    "bev_from_image": "expected {rows: 3, cols: 3, data: [9 numbers]}",
}


# -------------------------------------------------------------------------- validation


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
    if _segments_cross(points[0], points[1], points[2], points[3]) or _segments_cross(points[1], points[2], points[3], points[0]):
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


def _segments_cross(a, b, c, d) -> bool:
    def side(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    return side(a, b, c) * side(a, b, d) < 0 and side(c, d, a) * side(c, d, b) < 0


def _check_homography(calibration: Calibration, source: str) -> None:
    key = f"{source}: siwnet.bev_from_image"
    matrix = np.asarray(calibration.bev_from_image, dtype=np.float64)
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        raise CalibrationError(f"{key}: expected a finite 3x3 matrix")
    normalised = _normalised_homography(matrix, calibration.image_size, calibration.bev_size)
    singular_values = np.linalg.svd(normalised, compute_uv=False) if np.any(normalised) else np.zeros(3)
    if singular_values[-1] <= 1e-12 * singular_values[0] or not singular_values[0] > 0:
        raise CalibrationError(f"{key}: the homography is singular; recompute it with `siwnet calibrate points` or `ground`")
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


def _normalised_homography(matrix: np.ndarray, image_size, bev_size) -> np.ndarray:
    """bev_from_image in coordinates scaled to about [-1, 1] on both sides, so that its
    condition number says something about the mapping rather than about pixel units."""

    def unit_from_pixels(size):
        w, h = size
        scale = 2.0 / max(w, h)
        return np.array([[scale, 0, -scale * (w - 1) / 2], [0, scale, -scale * (h - 1) / 2], [0, 0, 1]])

    normalised = unit_from_pixels(bev_size) @ matrix @ np.linalg.inv(unit_from_pixels(image_size))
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
    if roi is not None:
        if not (roi["near"] > 0 and roi["far"] > roi["near"] and roi["left"] + roi["right"] > 0):
            raise CalibrationError(
                f"{source}: siwnet.ground_roi_m: {roi}; expected 0 < near < far and left + right > 0 (metres)"
            )
    if mount is not None:
        if not mount["height_m"] > 0:
            raise CalibrationError(f"{source}: siwnet.mount.height_m: {mount['height_m']}; expected the camera height above the road (> 0 m)")
        for key in ("pitch_deg", "roll_deg", "yaw_deg"):
            if not abs(mount[key]) < 90:
                raise CalibrationError(f"{source}: siwnet.mount.{key}: {mount[key]}; expected an angle between -90 and 90 degrees")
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


# --------------------------------------------------------------------- field parsing


def _require_mapping(value, source: str, key: str, expected: str) -> None:
    if not isinstance(value, dict):
        if key == "the file":
            held = "nothing" if value is None else _describe(value)
            raise CalibrationError(f"{source}: holds {held}; expected {expected}")
        raise CalibrationError(f"{source}: {key}: {_describe(value)}; expected {expected}")


def _reject_unknown(mapping: dict, known: tuple, source: str, prefix: str) -> None:
    for key in mapping:
        if key not in known:
            raise CalibrationError(f"{source}: {prefix}{key}: unknown key; expected only {', '.join(known)}")


def _describe(value) -> str:
    if value is None:
        return "empty"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) < 40 else text[:37] + '...'}"


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _finite(value, source: str, key: str) -> float:
    if not _is_number(value):
        raise CalibrationError(f"{source}: {key}: {_describe(value)}; expected a number")
    if not math.isfinite(value):
        raise CalibrationError(f"{source}: {key}: {value!r} is not finite; expected a finite number")
    return float(value)


def _number_list(value, count: int, source: str, key: str) -> list[float]:
    if not (isinstance(value, list) and len(value) == count):
        raise CalibrationError(f"{source}: {key}: {_describe(value)}; expected a list of {count} numbers")
    return [_finite(item, source, f"{key}[{i}]") for i, item in enumerate(value)]


def _int_pair(value, source: str, key: str, low: int, high: int) -> tuple[int, int]:
    if not (isinstance(value, list) and len(value) == 2 and all(_is_int(v) and low <= v <= high for v in value)):
        raise CalibrationError(f"{source}: {key}: {value!r}; expected [width, height], integers from {low} to {high}")
    return (value[0], value[1])


def _matrix(value, rows: int, cols: int, source: str, key: str) -> np.ndarray:
    expected = f"expected {{rows: {rows}, cols: {cols}, data: [{rows * cols} numbers]}}"
    if not isinstance(value, dict) or set(value) != {"rows", "cols", "data"}:
        raise CalibrationError(f"{source}: {key}: {_describe(value)}; {expected}")
    if value["rows"] != rows or value["cols"] != cols or not _is_int(value["rows"]) or not _is_int(value["cols"]):
        raise CalibrationError(f"{source}: {key}: rows {value['rows']!r}, cols {value['cols']!r}; {expected}")
    data = value["data"]
    if not (isinstance(data, list) and len(data) == rows * cols):
        raise CalibrationError(f"{source}: {key}.data: {_describe(data)}; {expected}")
    return np.array([_finite(item, source, f"{key}.data[{i}]") for i, item in enumerate(data)]).reshape(rows, cols)


def _number_mapping(value, known: tuple, required: tuple, source: str, key: str) -> dict | None:
    if value is None:
        return None
    _require_mapping(value, source, key, f"a mapping with {', '.join(known)}")
    _reject_unknown(value, known, source, f"{key}.")
    for name in required:
        if name not in value:
            raise CalibrationError(f"{source}: {key}.{name}: missing; expected a number")
    return {name: _finite(value[name], source, f"{key}.{name}") for name in known if name in value}


# ---------------------------------------------------------------------------- saving


def calibration_to_mapping(calibration: Calibration) -> dict:
    """Plain data in the file's key order (ROS keys first, then the siwnet block)."""
    document = {
        "image_width": int(calibration.image_width),
        "image_height": int(calibration.image_height),
        "camera_name": calibration.camera_name,
    }
    if calibration.camera_matrix is not None:
        document["camera_matrix"] = _matrix_mapping(calibration.camera_matrix)
    if calibration.distortion_coefficients is not None:
        document["distortion_model"] = calibration.distortion_model
        document["distortion_coefficients"] = _matrix_mapping(np.reshape(calibration.distortion_coefficients, (1, -1)))
    document.update(calibration.extra)
    siwnet = {
        "version": FORMAT_VERSION,
        "bev_size": [int(calibration.bev_size[0]), int(calibration.bev_size[1])],
        "roi_image_points": [[_stored(x), _stored(y)] for x, y in np.asarray(calibration.roi_image_points)],
        "bev_from_image": _matrix_mapping(calibration.bev_from_image),
    }
    if calibration.ground_roi_m is not None:
        siwnet["ground_roi_m"] = {key: float(calibration.ground_roi_m[key]) for key in GROUND_ROI_KEYS}
    if calibration.mount is not None:
        siwnet["mount"] = {key: float(calibration.mount[key]) for key in MOUNT_KEYS}
    document["siwnet"] = siwnet
    return document


def _matrix_mapping(matrix: np.ndarray) -> dict:
    matrix = np.asarray(matrix, dtype=np.float64)
    # Round-off residue (1e-18 where the exact value is 0) would make files differ from
    # one machine to the next; it is far below anything the mapping can notice.
    cleaned = np.where(np.abs(matrix) < 1e-14 * np.abs(matrix).max(), 0.0, matrix)
    return {"rows": matrix.shape[0], "cols": matrix.shape[1], "data": [_stored(v) for v in cleaned.ravel()]}


def _stored(value: float) -> float:
    """12 significant digits: reproducible across machines, and still 1e-9 px accurate."""
    return float(f"{float(value):.12g}") + 0.0


def save_calibration(calibration: Calibration, path: str | os.PathLike) -> None:
    """Validate, then write atomically (a failed save leaves any existing file untouched)."""
    path = Path(path)
    validate(calibration, str(path))
    text = HEADER + yaml.safe_dump(calibration_to_mapping(calibration), sort_keys=False, default_flow_style=None, width=4096)
    # A fresh name beside the target ("x" mode honours the umask, unlike mkstemp's 0600).
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(temporary, "x", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
