"""Reading the per-camera calibration file (docs/calibration.md) into a Calibration.

The top-level keys are those of a ROS camera_info YAML, so such a file can be extended in
place with a `siwnet:` block. Parsing checks the keys, types and shapes of every value;
load_calibration then validates the geometry (validation.py), and reports the first
problem as one line naming the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any

import numpy as np

from siwnet.calibration import lens
from siwnet.calibration.calibration import (
    FILE_VERSION,
    GROUND_ROI_KEYS,
    MOUNT_KEYS,
    Calibration,
    CalibrationError,
    CameraInfo,
)
from siwnet.calibration.safe_yaml import YamlFileError, load_yaml_file, load_yaml_text
from siwnet.calibration.validation import validate
from siwnet.calibration.wheel_tracks import tracks_from_mapping

MAX_IMAGE_SIDE = 16384
MAX_BEV_SIDE = 4096

ROS_KEYS = (
    "image_width",
    "image_height",
    "camera_name",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
)
# Other camera_info keys, kept verbatim so that a ROS file survives being extended.
ROS_EXTRA_KEYS = ("rectification_matrix", "projection_matrix", "binning_x", "binning_y", "roi")
# A value as yaml.safe_load gave it, before the checks below have looked at it.
YamlValue = Any

SIWNET_KEYS = ("version", "bev_size", "roi_image_points", "bev_from_image", "ground_roi_m", "mount", "wheel_tracks")


def load_calibration(path: str | os.PathLike[str]) -> Calibration:
    """Read and validate a calibration file; raises CalibrationError (one line)."""
    source = str(path)
    document = _read(path, source)
    if isinstance(document, dict) and "siwnet" not in document and "image_width" in document:
        raise CalibrationError(
            f"{source}: siwnet: missing; this looks like a plain camera_info file: "
            "make a calibration from it with `siwnet calibrate ground`"
        )
    calibration = calibration_from_mapping(document, source)
    validate(calibration, source)
    return calibration


def calibration_from_text(text: str, source: str = "calibration") -> Calibration:
    """Parse and validate the text of a calibration file exactly as load_calibration reads a file."""
    try:
        document = load_yaml_text(text)
    except YamlFileError as error:
        raise CalibrationError(f"{source}: {error}") from None
    calibration = calibration_from_mapping(document, source)
    validate(calibration, source)
    return calibration


def load_camera_info(path: str | os.PathLike[str]) -> CameraInfo:
    """Read the intrinsics of a ROS camera_info YAML (a siwnet block, if any, is ignored)."""
    source = str(path)
    document = _read(path, source)
    _require_mapping(
        document, source, "the file", "a ROS camera_info mapping (image_width, image_height, camera_matrix, ...)"
    )
    document = {key: value for key, value in document.items() if key != "siwnet"}
    info = _camera_info_from_mapping(document, source)
    if info.camera_matrix is None:
        raise CalibrationError(
            f"{source}: camera_matrix: missing; expected {{rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}}"
        )
    return info


def _read(path: str | os.PathLike[str], source: str) -> YamlValue:
    try:
        return load_yaml_file(path)
    except YamlFileError as error:
        raise CalibrationError(f"{source}: {error}") from None


def calibration_from_mapping(document: YamlValue, source: str = "calibration") -> Calibration:
    """Parse the plain data of a calibration file (types and shapes; see `validate`)."""
    _require_mapping(document, source, "the file", "a mapping with image_width, image_height and a siwnet block")
    siwnet = document.get("siwnet")
    info = _camera_info_from_mapping({k: v for k, v in document.items() if k != "siwnet"}, source)
    if siwnet is None:
        raise CalibrationError(
            f"{source}: siwnet: missing; expected the siwnet block (version, bev_size, "
            "roi_image_points, bev_from_image; see docs/calibration.md)"
        )
    _require_mapping(siwnet, source, "siwnet", "a mapping with version, bev_size, roi_image_points, bev_from_image")
    _reject_unknown(siwnet, SIWNET_KEYS, source, "siwnet.")
    for key in ("version", "bev_size", "roi_image_points", "bev_from_image"):
        if key not in siwnet:
            raise CalibrationError(f"{source}: siwnet.{key}: missing; {_EXPECTED[key]}")
    version = siwnet["version"]
    if not _is_int(version) or version != FILE_VERSION:
        raise CalibrationError(f"{source}: siwnet.version: {_shown(version)} is not supported; expected {FILE_VERSION}")
    bev_size = _int_pair(siwnet["bev_size"], source, "siwnet.bev_size", 2, MAX_BEV_SIDE)
    points = siwnet["roi_image_points"]
    if not (isinstance(points, list) and len(points) == 4):
        raise CalibrationError(
            f"{source}: siwnet.roi_image_points: {_describe(points)}; {_EXPECTED['roi_image_points']}"
        )
    roi_image_points = np.array(
        [_number_list(point, 2, source, f"siwnet.roi_image_points[{i}]") for i, point in enumerate(points)]
    )
    bev_from_image = _matrix(siwnet["bev_from_image"], 3, 3, source, "siwnet.bev_from_image")
    ground_roi_m = _number_mapping(
        siwnet.get("ground_roi_m"), GROUND_ROI_KEYS, GROUND_ROI_KEYS, source, "siwnet.ground_roi_m"
    )
    mount = _number_mapping(siwnet.get("mount"), MOUNT_KEYS, ("height_m",), source, "siwnet.mount")
    if mount is not None:
        mount = {key: mount.get(key, 0.0) for key in MOUNT_KEYS}
    intrinsics = {field.name: getattr(info, field.name) for field in dataclasses.fields(CameraInfo)}
    return Calibration(
        **intrinsics,
        bev_size=bev_size,
        roi_image_points=roi_image_points,
        bev_from_image=bev_from_image,
        ground_roi_m=ground_roi_m,
        mount=mount,
        wheel_tracks=tracks_from_mapping(siwnet.get("wheel_tracks"), source),
    )


def _camera_info_from_mapping(document: dict[str, YamlValue], source: str) -> CameraInfo:
    _reject_unknown(document, ROS_KEYS + ROS_EXTRA_KEYS, source, "")
    for key in ("image_width", "image_height"):
        if key not in document:
            raise CalibrationError(f"{source}: {key}: missing; expected the frame size in pixels (an integer)")
        value = document[key]
        if not _is_int(value) or not 1 <= value <= MAX_IMAGE_SIDE:
            raise CalibrationError(f"{source}: {key}: {_shown(value)}; expected an integer from 1 to {MAX_IMAGE_SIDE}")
    camera_name = document.get("camera_name", "camera")
    if not isinstance(camera_name, str):
        raise CalibrationError(f"{source}: camera_name: {_describe(camera_name)}; expected a text")
    camera_matrix = None
    if document.get("camera_matrix") is not None:
        camera_matrix = _matrix(document["camera_matrix"], 3, 3, source, "camera_matrix")
        fx, _skew, _cx, zero_a, fy, _cy, zero_b, zero_c, one = camera_matrix.ravel()
        if not (fx > 0 and fy > 0 and zero_a == 0 and zero_b == 0 and zero_c == 0 and one == 1):
            raise CalibrationError(
                f"{source}: camera_matrix: {camera_matrix.ravel().tolist()} is not a camera matrix; "
                "expected [fx, 0, cx, 0, fy, cy, 0, 0, 1] with fx, fy > 0"
            )
    model = document.get("distortion_model")
    coefficients = None
    if document.get("distortion_coefficients") is not None:
        if model is None:
            raise CalibrationError(
                f"{source}: distortion_model: missing; expected one of {', '.join(lens.DISTORTION_MODELS)}"
            )
        if not isinstance(model, str) or model not in lens.DISTORTION_MODELS:
            raise CalibrationError(
                f"{source}: distortion_model: {_shown(model)} is not supported; "
                f"expected one of {', '.join(lens.DISTORTION_MODELS)}"
            )
        count = lens.DISTORTION_MODELS[model]
        coefficients = _matrix(document["distortion_coefficients"], 1, count, source, "distortion_coefficients").ravel()
        if lens.has_distortion(coefficients) and camera_matrix is None:
            raise CalibrationError(f"{source}: camera_matrix: missing; distortion_coefficients need the camera matrix")
    elif model is not None and not isinstance(model, str):
        raise CalibrationError(f"{source}: distortion_model: {_describe(model)}; expected a model name")
    extra: dict[str, YamlValue] = {}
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
    "version": f"expected {FILE_VERSION}",
    "bev_size": "expected [width, height] of the warp output, e.g. [324, 324]",
    "roi_image_points": "expected four [x, y] image points TL, TR, BR, BL",
    "bev_from_image": "expected {rows: 3, cols: 3, data: [9 numbers]}",
}


# --------------------------------------------------------------------- field parsing


def _require_mapping(value: YamlValue, source: str, key: str, expected: str) -> None:
    if not isinstance(value, dict):
        if key == "the file":
            held = "nothing" if value is None else _describe(value)
            raise CalibrationError(f"{source}: holds {held}; expected {expected}")
        raise CalibrationError(f"{source}: {key}: {_describe(value)}; expected {expected}")


def _reject_unknown(mapping: dict[str, YamlValue], known: tuple[str, ...], source: str, prefix: str) -> None:
    for key in mapping:
        if key not in known:
            raise CalibrationError(f"{source}: {prefix}{key}: unknown key; expected only {', '.join(known)}")


def _describe(value: YamlValue) -> str:
    if value is None:
        return "empty"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a mapping"
    return f"{type(value).__name__} {_shown(value)}"


def _shown(value: YamlValue) -> str:
    """repr cut to a readable length; an integer of hundreds of digits is described, not printed."""
    if _is_int(value) and abs(value) >= 10**12:
        return f"<an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits>"
    text = repr(value)
    return text if len(text) < 40 else text[:37] + "..."


def _is_int(value: YamlValue) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: YamlValue) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _finite(value: YamlValue, source: str, key: str) -> float:
    if not _is_number(value):
        raise CalibrationError(f"{source}: {key}: {_describe(value)}; expected a number")
    try:
        number = float(value)  # an integer beyond the float range overflows
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise CalibrationError(f"{source}: {key}: {_shown(value)} is not finite; expected a finite number")
    return number


def _number_list(value: YamlValue, count: int, source: str, key: str) -> list[float]:
    if not (isinstance(value, list) and len(value) == count):
        raise CalibrationError(f"{source}: {key}: {_describe(value)}; expected a list of {count} numbers")
    return [_finite(item, source, f"{key}[{i}]") for i, item in enumerate(value)]


def _int_pair(value: YamlValue, source: str, key: str, low: int, high: int) -> tuple[int, int]:
    if not (isinstance(value, list) and len(value) == 2 and all(_is_int(v) and low <= v <= high for v in value)):
        shown = f"[{', '.join(_shown(v) for v in value)}]" if isinstance(value, list) else _describe(value)
        raise CalibrationError(f"{source}: {key}: {shown}; expected [width, height], integers from {low} to {high}")
    return (value[0], value[1])


def _matrix(value: YamlValue, rows: int, cols: int, source: str, key: str) -> np.ndarray:
    expected = f"expected {{rows: {rows}, cols: {cols}, data: [{rows * cols} numbers]}}"
    if not isinstance(value, dict) or set(value) != {"rows", "cols", "data"}:
        raise CalibrationError(f"{source}: {key}: {_describe(value)}; {expected}")
    if value["rows"] != rows or value["cols"] != cols or not _is_int(value["rows"]) or not _is_int(value["cols"]):
        raise CalibrationError(
            f"{source}: {key}: rows {_shown(value['rows'])}, cols {_shown(value['cols'])}; {expected}"
        )
    data = value["data"]
    if not (isinstance(data, list) and len(data) == rows * cols):
        raise CalibrationError(f"{source}: {key}.data: {_describe(data)}; {expected}")
    return np.array([_finite(item, source, f"{key}.data[{i}]") for i, item in enumerate(data)]).reshape(rows, cols)


def _number_mapping(
    value: YamlValue, known: tuple[str, ...], required: tuple[str, ...], source: str, key: str
) -> dict[str, float] | None:
    if value is None:
        return None
    _require_mapping(value, source, key, f"a mapping with {', '.join(known)}")
    _reject_unknown(value, known, source, f"{key}.")
    for name in required:
        if name not in value:
            raise CalibrationError(f"{source}: {key}.{name}: missing; expected a number")
    return {name: _finite(value[name], source, f"{key}.{name}") for name in known if name in value}
