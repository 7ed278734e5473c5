"""The left and right wheel tracks: two strips on the ground along the ROI, one under each
side's wheels, and the BEV columns each covers.

The strips run the whole ROI's depth. They are given in metres (the distance between the
wheel centres and the width of each strip) and placed from the ROI's lateral extent on the
ground: `ground_roi_m` where the file has the ground geometry, else the ROI's width in
metres (`roi_width_m`, with the ROI taken as centred on the vehicle). Both the ground ROI
and the BEV are rectangles related by a scale, so a lateral position y (metres, positive
left) falls on the BEV column x = (left - y) / (left + right) * (W - 1): column 0 is the
ROI's left edge, W - 1 its right edge (pixel centres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from siwnet.calibration.calibration import Calibration, CalibrationError

TRACK_NAMES = ("left", "right")
TRACK_KEYS = ("track_width_m", "strip_width_m", "roi_width_m")
# A car's track is about 1.5 m, a lorry's 2.1 m; beyond these a value is a typing error.
MAX_TRACK_WIDTH_M = 4.0
MIN_STRIP_WIDTH_M = 0.05
MAX_ROI_WIDTH_M = 50.0
# A strip narrower than this many BEV pixels carries too little of the road to judge it.
MIN_STRIP_COLUMNS = 4.0


@dataclass(frozen=True)
class WheelTracks:
    """The wheel tracks of a calibration file's `siwnet.wheel_tracks` block (metres)."""

    track_width_m: float  # between the left and right wheel centres
    strip_width_m: float  # of each strip, centred on its wheel
    roi_width_m: float | None = None  # the ROI's width on the ground; only without ground_roi_m


def lateral_extent(calibration: Calibration, tracks: WheelTracks) -> tuple[float, float]:
    """(left, right): metres of ROI either side of the vehicle's centre line."""
    if calibration.ground_roi_m is not None:
        return calibration.ground_roi_m["left"], calibration.ground_roi_m["right"]
    if tracks.roi_width_m is None:
        raise CalibrationError("wheel tracks need the ROI's metric width: ground_roi_m, or roi_width_m")
    return tracks.roi_width_m / 2, tracks.roi_width_m / 2


def track_columns(calibration: Calibration, tracks: WheelTracks) -> dict[str, tuple[float, float]]:
    """BEV column span [first, last] (continuous, pixel centres at integers) of each strip."""
    left, right = lateral_extent(calibration, tracks)
    last_column = calibration.bev_size[0] - 1
    columns = {}
    for name, side in zip(TRACK_NAMES, (1.0, -1.0)):
        centre = side * tracks.track_width_m / 2
        spans = [
            (left - y) / (left + right) * last_column
            for y in (centre + tracks.strip_width_m / 2, centre - tracks.strip_width_m / 2)
        ]
        columns[name] = (min(spans), max(spans))
    return columns


def column_weights(span: tuple[float, float], bev_width: int, cells: int) -> list[float]:
    """Share of each of `cells` equal column bands of a `bev_width`-pixel BEV that a strip covers.

    Band j spans BEV pixels j * W / cells ... (j + 1) * W / cells (edges at pixel borders, so
    pixel x spans x - 0.5 ... x + 0.5); the weights are the strip's overlap with each band,
    normalised to sum to 1. With cells = W they weight BEV columns (the labels of synth), with
    cells = the feature map's width its columns (the per-track model's pooling).
    """
    first, last = span[0] + 0.5, span[1] + 0.5  # pixel-border coordinates
    band = bev_width / cells
    overlaps = [max(0.0, min(last, (j + 1) * band) - max(first, j * band)) for j in range(cells)]
    total = sum(overlaps)
    if not total > 0:
        raise CalibrationError(f"a wheel track's strip {span} lies outside the {bev_width}-pixel BEV")
    return [overlap / total for overlap in overlaps]


def check_wheel_tracks(calibration: Calibration, source: str) -> None:
    """The tracks must be finite, in range, apart from each other and inside the ROI; CalibrationError."""
    tracks = calibration.wheel_tracks
    if tracks is None:
        return
    key = f"{source}: siwnet.wheel_tracks"
    values = {"track_width_m": tracks.track_width_m, "strip_width_m": tracks.strip_width_m}
    if tracks.roi_width_m is not None:
        values["roi_width_m"] = tracks.roi_width_m
    for name, value in values.items():
        if not math.isfinite(value):
            raise CalibrationError(f"{key}.{name}: {value}; expected a finite number of metres")
    if not 0 < tracks.track_width_m <= MAX_TRACK_WIDTH_M:
        raise CalibrationError(
            f"{key}.track_width_m: {tracks.track_width_m:g}; expected the distance between the "
            f"wheel centres, above 0 and at most {MAX_TRACK_WIDTH_M:g} m"
        )
    if not MIN_STRIP_WIDTH_M <= tracks.strip_width_m < tracks.track_width_m:
        raise CalibrationError(
            f"{key}.strip_width_m: {tracks.strip_width_m:g}; expected at least "
            f"{MIN_STRIP_WIDTH_M:g} m and less than track_width_m ({tracks.track_width_m:g}), "
            "so that the strips do not overlap"
        )
    if calibration.ground_roi_m is not None and tracks.roi_width_m is not None:
        raise CalibrationError(
            f"{key}.roi_width_m: the file has ground_roi_m, which sets the ROI's width; remove roi_width_m"
        )
    if calibration.ground_roi_m is None:
        if tracks.roi_width_m is None:
            raise CalibrationError(
                f"{key}.roi_width_m: missing; without ground_roi_m the ROI's width on the "
                "ground (metres) places the tracks: give it to `siwnet calibrate tracks`"
            )
        if not 0 < tracks.roi_width_m <= MAX_ROI_WIDTH_M:
            raise CalibrationError(
                f"{key}.roi_width_m: {tracks.roi_width_m:g}; expected the ROI's width on the "
                f"ground, above 0 and at most {MAX_ROI_WIDTH_M:g} m"
            )
    left, right = lateral_extent(calibration, tracks)
    reach = (tracks.track_width_m + tracks.strip_width_m) / 2
    if reach > left + 1e-9 or reach > right + 1e-9:
        raise CalibrationError(
            f"{key}: the strips reach {reach:g} m either side of the centre line, beyond the ROI "
            f"({left:g} m left, {right:g} m right); expected a narrower track or strip, or a wider ROI"
        )
    for name, (first, last) in track_columns(calibration, tracks).items():
        if last - first < MIN_STRIP_COLUMNS:
            raise CalibrationError(
                f"{key}: the {name} strip covers {last - first:.2f} BEV columns, fewer than "
                f"{MIN_STRIP_COLUMNS:g}; expected a wider strip or a larger BEV"
            )


def tracks_from_mapping(value: object, source: str) -> WheelTracks | None:
    """Parse `siwnet.wheel_tracks` (types only; check_wheel_tracks checks the values)."""
    if value is None:
        return None
    key = f"{source}: siwnet.wheel_tracks"
    if not isinstance(value, dict):
        raise CalibrationError(f"{key}: expected a mapping with track_width_m, strip_width_m[, roi_width_m]")
    for name in value:
        if name not in TRACK_KEYS:
            raise CalibrationError(f"{key}.{name}: unknown key; expected only {', '.join(TRACK_KEYS)}")
    numbers = {}
    for name in TRACK_KEYS:
        if name not in value:
            if name == "roi_width_m":
                continue
            raise CalibrationError(f"{key}.{name}: missing; expected a number of metres")
        number = value[name]
        if isinstance(number, bool) or not isinstance(number, (int, float)):
            raise CalibrationError(f"{key}.{name}: {type(number).__name__}; expected a number of metres")
        try:
            numbers[name] = float(number)
        except OverflowError:
            raise CalibrationError(f"{key}.{name}: a number beyond the float range; expected metres") from None
    return WheelTracks(**numbers)


def tracks_to_mapping(tracks: WheelTracks) -> dict[str, float]:
    document = {"track_width_m": float(tracks.track_width_m), "strip_width_m": float(tracks.strip_width_m)}
    if tracks.roi_width_m is not None:
        document["roi_width_m"] = float(tracks.roi_width_m)
    return document
