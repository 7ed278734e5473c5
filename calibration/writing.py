"""Writing a Calibration to the per-camera calibration file.

The file is reproducible byte for byte across machines (ROS keys first, then the siwnet
block; numbers rounded to 12 significant digits), and a save validates first and
replaces the file atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from siwnet.calibration.calibration import (
    FILE_VERSION,
    GROUND_ROI_KEYS,
    MOUNT_KEYS,
    Calibration,
    CalibrationError,
)
from siwnet.calibration.reading import calibration_from_text
from siwnet.calibration.validation import validate
from siwnet.calibration.wheel_tracks import tracks_to_mapping
from siwnet.regular_files import replacing

HEADER = "# SIWNet camera calibration, format version 1 (ROS camera_info keys + siwnet block).\n"


def calibration_to_mapping(calibration: Calibration) -> dict[str, Any]:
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
        "version": FILE_VERSION,
        "bev_size": [int(calibration.bev_size[0]), int(calibration.bev_size[1])],
        "roi_image_points": [[_stored(x), _stored(y)] for x, y in np.asarray(calibration.roi_image_points)],
        "bev_from_image": _matrix_mapping(calibration.bev_from_image),
    }
    if calibration.ground_roi_m is not None:
        siwnet["ground_roi_m"] = {key: float(calibration.ground_roi_m[key]) for key in GROUND_ROI_KEYS}
    if calibration.mount is not None:
        siwnet["mount"] = {key: float(calibration.mount[key]) for key in MOUNT_KEYS}
    if calibration.wheel_tracks is not None:
        siwnet["wheel_tracks"] = tracks_to_mapping(calibration.wheel_tracks)
    document["siwnet"] = siwnet
    return document


def _matrix_mapping(matrix: np.ndarray) -> dict[str, Any]:
    matrix = np.asarray(matrix, dtype=np.float64)
    # Round-off residue (1e-18 where the exact value is 0) would make files differ from
    # one machine to the next; it is far below anything the mapping can notice.
    cleaned = np.where(np.abs(matrix) < 1e-14 * np.abs(matrix).max(), 0.0, matrix)
    return {"rows": matrix.shape[0], "cols": matrix.shape[1], "data": [_stored(v) for v in cleaned.ravel()]}


def _stored(value: float) -> float:
    """12 significant digits: reproducible across machines, and still 1e-9 px accurate."""
    return float(f"{float(value):.12g}") + 0.0


def save_calibration(calibration: Calibration, path: str | os.PathLike[str]) -> None:
    """Validate, then write atomically (a failed save leaves any existing file untouched).

    Only a regular file is replaced: NotARegularFileError (an OSError) for a device or FIFO.
    """
    path = Path(path)
    validate(calibration, str(path))
    text = HEADER + yaml.safe_dump(
        calibration_to_mapping(calibration), sort_keys=False, default_flow_style=None, width=4096
    )
    # What is written must read back: the same checks as load_calibration (limits, types,
    # the geometry after rounding), so that no tool writes a file that `check` refuses.
    try:
        calibration_from_text(text, str(path))
    except CalibrationError as error:
        raise CalibrationError(f"{error} (not written)") from None
    with replacing(path, "w", encoding="utf-8") as stream:
        stream.write(text)
