"""The preview picture: the frame with the ROI drawn on it and the warped BEV beside it,
so a person sees at a glance whether the ROI sits on the lane."""

from __future__ import annotations

import cv2
import numpy as np

from siwnet.calibration import geometry
from siwnet.calibration.calibration import Calibration
from siwnet.calibration.warp import BevWarp
from siwnet.calibration.wheel_tracks import track_columns
from siwnet.text_escape import escape_text

ROI_BGR = (40, 220, 40)
DISTANCE_BGR = (0, 200, 255)
TEXT_BGR = (255, 255, 255)
TRACK_BGR = {"left": (255, 160, 0), "right": (200, 0, 255)}


def bev_outline(bev_size: tuple[int, int], steps: int = 48) -> np.ndarray:
    """Points along the BEV border (clockwise from TL); curved in the frame when the lens
    distorts, so the outline is sampled rather than drawn corner to corner."""
    width, height = bev_size
    t = np.linspace(0.0, 1.0, steps, endpoint=False)
    right, bottom = width - 1, height - 1
    return np.concatenate(
        [
            np.stack([t * right, 0 * t], 1),
            np.stack([right + 0 * t, t * bottom], 1),
            np.stack([(1 - t) * right, bottom + 0 * t], 1),
            np.stack([0 * t, (1 - t) * bottom], 1),
        ]
    )


def distance_rows(calibration: Calibration, step_m: float = 2.0) -> list[tuple[float, float]]:
    """(metres ahead, BEV row) of the whole multiples of step_m inside a metric ROI."""
    roi = calibration.ground_roi_m
    if roi is None:
        return []
    height = calibration.bev_size[1]
    rows = []
    for metres in np.arange(np.ceil(roi["near"] / step_m) * step_m, roi["far"] + 1e-9, step_m):
        # BEV rows run linearly from far (row 0) to near (row H-1).
        rows.append((float(metres), (roi["far"] - metres) / (roi["far"] - roi["near"]) * (height - 1)))
    return rows


def draw_preview(
    calibration: Calibration, frame: np.ndarray, antialias: bool = False, width: int | None = None
) -> np.ndarray:
    """Frame with ROI (left) and BEV scaled to the frame's height (right), as one BGR image."""
    bev = BevWarp(calibration, antialias=antialias).warp(frame)
    picture = frame.copy()
    frame_height = frame.shape[0]
    thickness = max(2, frame_height // 300)
    font_scale = frame_height / 900
    outline = calibration.frame_from_bev_points(bev_outline(calibration.bev_size))
    cv2.polylines(picture, [np.round(outline).astype(np.int32)], True, ROI_BGR, thickness, cv2.LINE_AA)
    corners = calibration.frame_from_bev_points(geometry.bev_corner_points(calibration.bev_size))
    for name, (x, y) in zip(("TL", "TR", "BR", "BL"), corners):
        cv2.circle(picture, (int(round(x)), int(round(y))), 2 * thickness, ROI_BGR, -1, cv2.LINE_AA)
        _label(picture, name, (x + 3 * thickness, y - 3 * thickness), font_scale)
    bev_width, bev_height = calibration.bev_size
    scale = frame_height / bev_height
    panel = cv2.resize(bev, (int(round(bev_width * scale)), frame_height), interpolation=cv2.INTER_LINEAR)
    for metres, row in distance_rows(calibration):
        line = calibration.frame_from_bev_points(np.stack([np.linspace(0, bev_width - 1, 32), np.full(32, row)], 1))
        cv2.polylines(
            picture, [np.round(line).astype(np.int32)], False, DISTANCE_BGR, max(1, thickness - 1), cv2.LINE_AA
        )
        panel_row = int(round((row + 0.5) * scale - 0.5))
        cv2.line(panel, (0, panel_row), (panel.shape[1] // 12, panel_row), DISTANCE_BGR, thickness, cv2.LINE_AA)
        _label(panel, f"{metres:g} m", (panel.shape[1] // 12 + 4 * thickness, panel_row + 4 * thickness), font_scale)
    _draw_tracks(calibration, picture, panel, scale, thickness, font_scale)
    _label(picture, _caption(calibration), (10 * thickness, 12 * thickness + 20 * font_scale), font_scale)
    _label(
        panel,
        f"BEV {bev_width}x{bev_height}{' anti-aliased' if antialias else ''}",
        (6 * thickness, panel.shape[0] - 8 * thickness),
        font_scale,
    )
    gap = np.zeros((frame_height, 2 * thickness, 3), np.uint8)
    combined = np.hstack([picture, gap, panel])
    if width is not None and width != combined.shape[1]:
        height = max(1, int(round(combined.shape[0] * width / combined.shape[1])))
        combined = cv2.resize(combined, (width, height), interpolation=cv2.INTER_AREA)
    return combined


def _draw_tracks(
    calibration: Calibration, picture: np.ndarray, panel: np.ndarray, scale: float, thickness: int, font_scale: float
) -> None:
    """Each wheel track's strip: its outline on the frame, its edges on the BEV panel."""
    if calibration.wheel_tracks is None:
        return
    height = calibration.bev_size[1]
    rows = np.linspace(0, height - 1, 32)
    for name, (first, last) in track_columns(calibration, calibration.wheel_tracks).items():
        colour = TRACK_BGR[name]
        strip = np.concatenate([np.stack([np.full(32, first), rows], 1), np.stack([np.full(32, last), rows[::-1]], 1)])
        outline = calibration.frame_from_bev_points(strip)
        cv2.polylines(picture, [np.round(outline).astype(np.int32)], True, colour, thickness, cv2.LINE_AA)
        for column in (first, last):
            x = int(round((column + 0.5) * scale - 0.5))
            cv2.line(panel, (x, 0), (x, panel.shape[0] - 1), colour, thickness, cv2.LINE_AA)
        centre = (first + last) / 2
        _label(panel, name, ((centre + 0.5) * scale - 20 * font_scale, 30 * font_scale + 6 * thickness), font_scale)


def _caption(calibration: Calibration) -> str:
    text = f"{escape_text(calibration.camera_name)} {calibration.image_width}x{calibration.image_height}"
    roi, mount = calibration.ground_roi_m, calibration.mount
    if roi is not None:
        text += f"  ROI {roi['near']:g}-{roi['far']:g} m ahead, {roi['left']:g} m left, {roi['right']:g} m right"
    if mount is not None:
        text += f"  camera {mount['height_m']:g} m up"
    return text


def _label(picture: np.ndarray, text: str, origin: tuple[float, float], font_scale: float) -> None:
    """White text on a dark outline, readable on snow and on asphalt alike."""
    x, y = int(round(origin[0])), int(round(origin[1]))
    thickness = max(1, int(round(2 * font_scale)))
    cv2.putText(picture, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, font_scale, (0, 0, 0), thickness + 3, cv2.LINE_AA)
    cv2.putText(picture, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, font_scale, TEXT_BGR, thickness, cv2.LINE_AA)
