"""The wheel tracks on a rendered picture (batch/render.py): each strip outlined on the frame where
the calibration's geometry puts it, its edges on the BEV inset, and its friction beside it.

A strip is BEV columns first ... last over the whole ROI depth (calibration/wheel_tracks.py);
its outline is traced through `frame_from_bev_points` (the lens included), so it lies on the
pixels the warp reads for that track. The colours are the preview's (calibration/preview.py).
"""

from __future__ import annotations

import cv2
import numpy as np

from siwnet.calibration.calibration import Calibration
from siwnet.calibration.preview import TRACK_BGR
from siwnet.calibration.wheel_tracks import track_columns
from siwnet.runtime.estimate import Estimate

OUTLINE_POINTS = 32  # along each long edge: a distorting lens curves it
FONT = cv2.FONT_HERSHEY_SIMPLEX


def strip_outlines(calibration: Calibration) -> dict[str, np.ndarray]:
    """Each track's strip outline in the calibration's frame pixels (Nx2): down its first column, up its last."""
    if calibration.wheel_tracks is None:
        return {}
    rows = np.linspace(0.0, calibration.bev_size[1] - 1.0, OUTLINE_POINTS)
    outlines = {}
    for name, (first, last) in track_columns(calibration, calibration.wheel_tracks).items():
        strip = np.concatenate(
            [
                np.stack([np.full(OUTLINE_POINTS, first), rows], 1),
                np.stack([np.full(OUTLINE_POINTS, last), rows[::-1]], 1),
            ]
        )
        outlines[name] = calibration.frame_from_bev_points(strip)
    return outlines


def draw_tracks(
    picture: np.ndarray,
    frame_width: int,
    calibration: Calibration,
    estimate: Estimate | None,
    inset: tuple[int, int, int],
) -> None:
    """Draw the strips onto `picture` (its top part: the frame scaled from frame_width pixels wide to
    the picture's width), their edges onto the inset at (left, top, side), each labelled with its
    track's name and, where the estimate has tracks, friction. The inset stays the BEV where no edge is."""
    if calibration.wheel_tracks is None:
        return
    scale = picture.shape[1] / frame_width
    left, top, side = inset
    saved = picture[top - 1 : top + side + 1, left - 1 : left + side + 1].copy()  # the frame's strips go under it
    labels = []
    for name, outline in strip_outlines(calibration).items():
        points = np.round(outline * scale).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(picture, [points], True, TRACK_BGR[name], 2, cv2.LINE_AA)
        track = None if estimate is None or estimate.tracks is None else estimate.tracks.get(name)
        near = outline[OUTLINE_POINTS - 1 : OUTLINE_POINTS + 1].mean(axis=0) * scale  # the strip's near end
        labels.append((name if track is None else f"{name} {track.friction:.2f}", near, TRACK_BGR[name]))
    picture[top - 1 : top + side + 1, left - 1 : left + side + 1] = saved
    for text, (x, y), colour in labels:
        (width, _), _ = cv2.getTextSize(text, FONT, 0.7, 2)
        label(picture, text, (int(round(x - width / 2)), int(round(y - 14))), 0.7, colour)
    bev_width = calibration.bev_size[0]
    for name, (first, last) in track_columns(calibration, calibration.wheel_tracks).items():
        for column in (first, last):
            x = left + inset_column(column, bev_width, side)
            cv2.line(picture, (x, top), (x, top + side - 1), TRACK_BGR[name], 1)


def inset_column(column: float, bev_width: int, side: int) -> int:
    """The inset pixel column (from the inset's left) of a BEV column: the inset is the BEV resized to side pixels."""
    return int(round((column + 0.5) * side / bev_width - 0.5))


def label(canvas: np.ndarray, text: str, origin: tuple[int, int], size: float, colour: tuple[int, int, int]) -> None:
    """Text in `colour` on a dark outline, readable on snow and on asphalt alike."""
    cv2.putText(canvas, text, origin, FONT, size, (0, 0, 0), 5, cv2.LINE_AA)
    cv2.putText(canvas, text, origin, FONT, size, colour, 2, cv2.LINE_AA)
