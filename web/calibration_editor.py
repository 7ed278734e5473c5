"""The state behind the calibration page: one frame, the calibration made from the page's
corners or ground geometry, its check figures, its BEV, and saving it.

Every calibration is made by siwnet.calibration (calibration_from_points, _from_ground)
and saved by its writer, so the page can produce nothing `siwnet calibrate check` refuses.
An input the calibration package refuses is kept as the page's problem, and nothing can
be saved until a valid one replaces it.
"""

from __future__ import annotations

import math
import os
import threading
from pathlib import Path

import cv2
import numpy as np

from siwnet.batch.track_drawing import strip_outlines
from siwnet.calibration import geometry, lens
from siwnet.calibration.calibration import Calibration, CalibrationError, CameraInfo
from siwnet.calibration.create import calibration_from_ground, calibration_from_points
from siwnet.calibration.preview import bev_outline
from siwnet.calibration.sampling import roi_area_px, sampling_across_edges, sampling_at_edges
from siwnet.calibration.warp import BevWarp, supersampling_for
from siwnet.calibration.wheel_tracks import WheelTracks, check_wheel_tracks, track_columns
from siwnet.calibration.writing import save_calibration
from siwnet.regular_files import NotARegularFileError, existing_regular_file
from siwnet.web.http_server import WebRequestError

# A first ROI for a camera without one: the paper's lane section on the SeeingThroughFog
# camera (TL, TR, BR, BL), as shares of the frame's width and height.
STARTING_ROI = np.array([[0.3745, 0.6592], [0.6547, 0.6592], [0.8922, 0.9355], [0.1372, 0.9355]])
GROUND_FIELDS = ("height_m", "near", "far", "left", "right", "pitch_deg", "roll_deg", "yaw_deg")
GROUND_DEFAULTS = {
    "near": 6.5,
    "far": 17.5,
    "left": 2.0,
    "right": 2.0,
    "pitch_deg": 0.0,
    "roll_deg": 0.0,
    "yaw_deg": 0.0,
}
CORNER_NAMES = ("TL", "TR", "BR", "BL")


def camera_info_of(calibration: Calibration) -> CameraInfo | None:
    """The intrinsics part of a calibration (None without a camera matrix)."""
    if calibration.camera_matrix is None:
        return None
    return CameraInfo(
        calibration.image_width,
        calibration.image_height,
        calibration.camera_name,
        calibration.camera_matrix,
        calibration.distortion_model,
        calibration.distortion_coefficients,
        dict(calibration.extra),
    )


class CalibrationEditor:
    """Thread-safe: the server answers requests on several threads."""

    def __init__(
        self,
        frame: np.ndarray,
        output: Path,
        may_replace: bool = False,
        calibration: Calibration | None = None,
        camera_info: CameraInfo | None = None,
        bev_size: tuple[int, int] | None = None,
    ):
        self.frame = frame
        self.output = Path(output)
        self.may_replace = may_replace
        self.camera_info = (
            camera_info
            if camera_info is not None
            else (camera_info_of(calibration) if calibration is not None else None)
        )
        self.camera_name = (
            calibration.camera_name
            if calibration is not None
            else (camera_info.camera_name if camera_info is not None else "camera")
        )
        self.bev_size = tuple(calibration.bev_size) if calibration is not None else (bev_size or (324, 324))
        self._lock = threading.Lock()
        # The one file a save may replace: with --force the file at OUT when the page started,
        # then the file this page last wrote. Another file there (or this one changed) is kept.
        try:
            self._replaceable = _identity(existing_regular_file(self.output)) if may_replace else None
        except NotARegularFileError:
            self._replaceable = None  # never replaced: save says why
        self._written = False
        self.version = 0
        self.problem: str | None = None
        self.saved: str | None = None
        height, width = frame.shape[:2]
        if calibration is None:
            calibration = self._from_points(STARTING_ROI * [width, height])
        BevWarp(calibration).check_frame(frame)  # FrameError: the frame is not of this camera
        self.calibration = calibration
        self._bev_png: tuple[int, bytes] | None = None
        self.frame_jpeg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes()

    # Inputs -------------------------------------------------------------------------

    def set_roi(self, body) -> dict:
        """PUT /api/roi: {"points": [[x, y] x4]} in undistorted image pixels (as in the file), or
        {"frame_points": ...} in the frame's own pixels (the page's: undistorted here when the lens distorts)."""
        key = next((key for key in ("points", "frame_points") if isinstance(body, dict) and key in body), None)
        if key is None:
            raise WebRequestError('expected {"points": [[x, y], [x, y], [x, y], [x, y]]} (TL, TR, BR, BL)')
        points = _four_points(body[key], key)
        if key == "frame_points" and self.camera_info is not None:
            points = lens.image_from_frame_points(
                self.camera_info.camera_matrix, self.camera_info.distortion_coefficients, points
            )
        return self._replace(lambda: self._from_points(points))

    def set_ground(self, body) -> dict:
        """PUT /api/ground: {"height_m", "near", "far", "left", "right", "pitch_deg", "roll_deg", "yaw_deg"}."""
        if self.camera_info is None:
            raise WebRequestError(
                "ground geometry needs the camera's intrinsics; start the page with a "
                "camera_info file or a calibration that has a camera matrix"
            )
        if not isinstance(body, dict):
            raise WebRequestError(f"expected an object with {', '.join(GROUND_FIELDS)}")
        unknown = sorted(set(body) - set(GROUND_FIELDS))
        if unknown:
            raise WebRequestError(f"unknown field {unknown[0]!r}; expected {', '.join(GROUND_FIELDS)}")
        values = {**GROUND_DEFAULTS, **self._ground_now(), **body}
        if "height_m" not in values:
            raise WebRequestError("height_m: missing; expected the camera height above the road in metres")
        values = {name: json_number(values[name], name) for name in GROUND_FIELDS}
        return self._replace(
            lambda: calibration_from_ground(
                self.camera_info,
                values["height_m"],
                values["near"],
                values["far"],
                values["left"],
                values["right"],
                values["pitch_deg"],
                values["roll_deg"],
                values["yaw_deg"],
                self.bev_size,
            )
        )

    def _from_points(self, points: np.ndarray) -> Calibration:
        height, width = self.frame.shape[:2]
        calibration = calibration_from_points(
            (width, height), points, self.bev_size, self.camera_name, self.camera_info, source="the ROI"
        )
        calibration.camera_name = self.camera_name
        return calibration

    def _replace(self, make) -> dict:
        with self._lock:
            try:
                calibration = self._with_tracks(make())
            except CalibrationError as error:
                self.problem = str(error)
                self.version += 1
                raise WebRequestError(self.problem) from None
            self.calibration, self.problem, self.saved = calibration, None, None
            self.version += 1
            return self._state()

    def _with_tracks(self, calibration: Calibration) -> Calibration:
        """The new ROI with the wheel tracks the file had: they are metres on the ground, so they
        carry over; without ground geometry the ROI's width comes from the file's or the last ground ROI."""
        tracks = self.calibration.wheel_tracks
        if tracks is None:
            return calibration
        roi_width_m = None
        if calibration.ground_roi_m is None:
            ground = self.calibration.ground_roi_m
            roi_width_m = tracks.roi_width_m if ground is None else ground["left"] + ground["right"]
        calibration.wheel_tracks = WheelTracks(tracks.track_width_m, tracks.strip_width_m, roi_width_m)
        check_wheel_tracks(calibration, "the ROI")
        return calibration

    def _ground_now(self) -> dict:
        calibration = self.calibration
        if calibration.ground_roi_m is None or calibration.mount is None:
            return {}
        return {**calibration.ground_roi_m, **calibration.mount}

    # Outputs ------------------------------------------------------------------------

    def state(self) -> dict:
        """GET /api/calibration."""
        with self._lock:
            return self._state()

    def _state(self) -> dict:
        calibration = self.calibration
        height, width = self.frame.shape[:2]
        return {
            "version": self.version,
            "image_size": [width, height],
            "bev_size": list(calibration.bev_size),
            "camera_name": calibration.camera_name,
            "has_intrinsics": self.camera_info is not None,
            "has_distortion": calibration.has_distortion,
            "mode": "ground" if calibration.ground_roi_m is not None else "points",
            "points": _rounded(calibration.roi_image_points),
            "frame_points": _rounded(
                calibration.frame_from_bev_points(geometry.bev_corner_points(calibration.bev_size))
            ),
            "frame_outline": _rounded(calibration.frame_from_bev_points(bev_outline(calibration.bev_size, 24))),
            "ground": self._ground_now() or None,
            "tracks": tracks_state(calibration),
            "check": check_figures(calibration),
            "problem": self.problem,
            "output": str(self.output),
            "saved": self.saved,
        }

    def bev_png(self) -> bytes:
        """GET /api/bev.png: the current calibration's BEV of the frame, warped by BevWarp as the runtime does."""
        with self._lock:
            version, calibration = self.version, self.calibration
            if self._bev_png is not None and self._bev_png[0] == version:
                return self._bev_png[1]
        png = cv2.imencode(".png", BevWarp(calibration).warp(self.frame))[1].tobytes()
        with self._lock:
            self._bev_png = (version, png)
        return png

    def save(self) -> dict:
        """POST /api/save: the calibration to the output file, with the package's own writer."""
        with self._lock:
            if self.problem is not None:
                raise WebRequestError(f"not saved: {self.problem}", 409)
            try:
                there = _identity(existing_regular_file(self.output))
            except NotARegularFileError as error:
                raise WebRequestError(f"cannot write {error}", 409) from None
            if there is not None and there != self._replaceable:
                raise WebRequestError(self._not_replaced(), 409)
            try:
                save_calibration(self.calibration, self.output)
                self._replaceable = _identity(existing_regular_file(self.output))
            except CalibrationError as error:
                raise WebRequestError(str(error), 409) from None
            except OSError as error:
                raise WebRequestError(f"cannot write {self.output}: {error.strerror or error}", 500) from None
            self._written = True
            self.saved = str(self.output)
            return self._state()

    def _not_replaced(self) -> str:
        if self._written:
            return (
                f"not saved: {self.output} was changed by another program since this page saved it; "
                "move that file away to save here, or save to another file"
            )
        if self.may_replace:
            return (
                f"not saved: {self.output} was changed by another program since this page started; "
                "move that file away to save here, or restart the page"
            )
        return f"not saved: {self.output} exists and this page was not allowed to replace it"


def tracks_state(calibration: Calibration) -> dict | None:
    """The wheel tracks as the page draws them (None without): each strip's outline in frame pixels
    (through the lens, as the warp reads it) and its BEV columns, and the file's metres."""
    tracks = calibration.wheel_tracks
    if tracks is None:
        return None
    columns = track_columns(calibration, tracks)
    return {
        "track_width_m": tracks.track_width_m,
        "strip_width_m": tracks.strip_width_m,
        "strips": {
            name: {"frame_outline": _rounded(outline), "bev_columns": [round(c, 3) for c in columns[name]]}
            for name, outline in strip_outlines(calibration).items()
        },
    }


def _identity(status: os.stat_result | None) -> tuple[int, int, int, int] | None:
    """What tells one file at a path from another (or from itself after a change): device, inode,
    size and modification time. A save replaces the file by a rename, so each save makes a new one."""
    return None if status is None else (status.st_dev, status.st_ino, status.st_size, status.st_mtime_ns)


def check_figures(calibration: Calibration) -> dict:
    """What `siwnet calibrate check` says of the warp: sampling at both edges, the
    anti-aliased sub-grid, the ROI's area, and warnings where the far edge is upsampled."""
    near_along, far_along = sampling_at_edges(calibration)
    near_across, far_across = sampling_across_edges(calibration)
    area = roi_area_px(calibration)
    warnings = [
        f"the far edge is upsampled {1 / value:.1f}x {name} ({value:.2f} frame px per BEV px); "
        "detail there is limited by the camera, not by the BEV"
        for name, value in (("across", far_along), ("in depth", far_across))
        if value < 1
    ]
    return {
        "sampling": {
            "near_across": round(near_along, 3),
            "near_in_depth": round(near_across, 3),
            "far_across": round(far_along, 3),
            "far_in_depth": round(far_across, 3),
        },
        "antialias_subsamples": list(supersampling_for(calibration)),
        "roi_area_px": round(area, 1),
        "roi_share": round(area / (calibration.image_width * calibration.image_height), 4),
        "warnings": warnings,
    }


def json_number(value: object, name: str) -> float:
    """A JSON number as a finite float; WebRequestError (400) for anything else: a string ("719"),
    a bool, null, or an integer too large for a float (which Python's JSON reads exactly)."""
    reason = _not_a_number(value)
    if reason is not None:
        raise WebRequestError(f"{name}: {reason}; expected a finite number")
    return float(value)  # type: ignore[arg-type]


def _not_a_number(value: object) -> str | None:
    """Why value is not a finite JSON number, or None when it is one."""
    shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
    if isinstance(value, str):
        return f"{shown} is a string, not a number"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{shown} is not a number"
    try:
        number = float(value)
    except OverflowError:
        return "an integer too large for any number of pixels or metres"
    return None if math.isfinite(number) else f"{shown} is not finite"


def _four_points(value: object, key: str) -> np.ndarray:
    form = f"{key}: expected four [x, y] number pairs (TL, TR, BR, BL)"
    if (
        not isinstance(value, list)
        or len(value) != 4
        or not all(isinstance(row, list) and len(row) == 2 for row in value)
    ):
        raise WebRequestError(form)
    for i, row in enumerate(value):
        for j, v in enumerate(row):
            reason = _not_a_number(v)
            if reason is not None:
                raise WebRequestError(f"{form}; [{i}][{j}]: {reason}")
    return np.array(value, dtype=np.float64)


def _rounded(points: np.ndarray) -> list[list[float]]:
    return [[round(float(x), 3), round(float(y), 3)] for x, y in np.asarray(points)]
