"""A picture per frame that a person reads at a glance (siwnet-infer --render DIR).

The frame with the road ROI outlined, the BEV the model saw as an inset, and a
gauge of the friction factor with its interval and the grip value. Where the camera file
has wheel tracks, their strips are drawn on the frame and on the inset (batch/track_drawing.py),
each with its friction when the model estimates the tracks. OpenCV drawing only.
"""

from __future__ import annotations

import hashlib
import os
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from siwnet.batch.track_drawing import draw_tracks, label
from siwnet.calibration.calibration import Calibration
from siwnet.calibration.preview import TRACK_BGR
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.regular_files import replacing
from siwnet.runtime.estimate import Estimate
from siwnet.text_escape import escape_text

RENDER_WIDTH = 1280  # the frame is shown at this width, whatever the camera's size
GAUGE_HEIGHT = 120
INSET_FRACTION = 0.28  # BEV inset side as a share of the picture width
FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE, BLACK, ROI_COLOUR = (255, 255, 255), (0, 0, 0), (0, 255, 255)


def friction_colour(friction: float) -> tuple[int, int, int]:
    """BGR from red (icy, f = 0) through yellow to green (dry, f = 1)."""
    f = float(np.clip(friction, 0.0, 1.0))
    red = 255 if f < 0.5 else int(round(255 * (1.0 - f) * 2))
    green = int(round(255 * f * 2)) if f < 0.5 else 255
    return (0, green, red)


def render_frame(
    frame: np.ndarray, bev: np.ndarray, estimate: Estimate, calibration: Calibration, interval_level: float
) -> np.ndarray:
    """The annotated picture of a frame as decoded (full size, or at a decode reduction)."""
    reduction = round(calibration.image_width / frame.shape[1])
    shown = calibration if reduction == 1 else calibration.scaled(reduction)
    picture = render_estimate(frame, shown.roi_image_points, bev, estimate, interval_level)
    if shown.wheel_tracks is not None:
        draw_tracks(picture, frame.shape[1], shown, estimate, inset_box(picture.shape[0] - GAUGE_HEIGHT))
    return picture


def inset_box(view_height: int) -> tuple[int, int, int]:
    """(left, top, side) of the BEV inset in a picture whose frame part is view_height rows."""
    side = min(int(RENDER_WIDTH * INSET_FRACTION), view_height - 20)
    return RENDER_WIDTH - side - 10, 10, side


def render_estimate(
    frame: np.ndarray,
    roi_image_points: np.ndarray,
    bev: np.ndarray,
    estimate: Estimate,
    interval_level: float = DEFAULT_INTERVAL_LEVEL,
) -> np.ndarray:
    """The annotated picture (BGR) for one frame and its estimate.

    roi_image_points are the calibration's TL, TR, BR, BL in the pixels of `frame`
    (scale them with the frame when it was decoded at reduced size).
    """
    scale = RENDER_WIDTH / frame.shape[1]
    height = int(round(frame.shape[0] * scale))
    view = cv2.resize(frame, (RENDER_WIDTH, height), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    roi = np.round(np.asarray(roi_image_points, dtype=np.float64) * scale).astype(np.int32)
    cv2.polylines(view, [roi.reshape(-1, 1, 2)], isClosed=True, color=ROI_COLOUR, thickness=3, lineType=cv2.LINE_AA)

    inset_left, inset_top, side = inset_box(height)
    inset = cv2.resize(bev, (side, side), interpolation=cv2.INTER_AREA)
    view[inset_top : inset_top + side, inset_left : inset_left + side] = inset
    cv2.rectangle(view, (RENDER_WIDTH - side - 11, 9), (RENDER_WIDTH - 10, 10 + side), WHITE, 2)
    _label(view, "BEV (model input)", (RENDER_WIDTH - side - 6, side + 36), 0.6)

    gauge = np.full((GAUGE_HEIGHT, RENDER_WIDTH, 3), 32, dtype=np.uint8)
    _draw_gauge(gauge, estimate, interval_level)
    return np.vstack([view, gauge])


def _draw_gauge(canvas: np.ndarray, estimate: Estimate, interval_level: float) -> None:
    left, right, top, bottom = 40, canvas.shape[1] - 40, 50, 80
    span = right - left

    def x_of(f: float) -> int:
        return left + int(round(float(np.clip(f, 0.0, 1.0)) * span))

    # Colour scale of the whole range, dimmed; the interval at full strength.
    for x in range(left, right):
        colour = friction_colour((x - left) / span)
        cv2.line(canvas, (x, top), (x, bottom), tuple(int(c * 0.35) for c in colour), 1)
    low, high = x_of(estimate.lower), x_of(estimate.upper)
    for x in range(low, max(high, low + 1)):
        cv2.line(canvas, (x, top), (x, bottom), friction_colour((x - left) / span), 1)
    cv2.rectangle(canvas, (low, top - 4), (max(high, low + 1), bottom + 4), WHITE, 2)
    point = x_of(estimate.friction)
    cv2.line(canvas, (point, top - 12), (point, bottom + 12), WHITE, 4)
    cv2.line(canvas, (point, top - 12), (point, bottom + 12), BLACK, 2)
    for tick in (0.0, 0.25, 0.5, 0.75, 1.0):
        x = x_of(tick)
        cv2.line(canvas, (x, bottom + 4), (x, bottom + 12), WHITE, 1)
        _label(canvas, f"{tick:g}", (x - 10, bottom + 32), 0.5)
    text = (
        f"friction {estimate.friction:.2f}   {interval_level:.0%} interval "
        f"[{estimate.lower:.2f}, {estimate.upper:.2f}]   grip {estimate.grip:.2f}"
    )
    _label(canvas, text, (left, 34), 0.8)
    x = 700
    for name, track in (estimate.tracks or {}).items():  # each wheel track: a mark above the bar, its numbers
        colour = TRACK_BGR.get(name, WHITE)
        point = x_of(track.friction)
        marker = np.array([[point - 7, top - 16], [point + 7, top - 16], [point, top - 4]], np.int32)
        cv2.fillPoly(canvas, [marker], colour, cv2.LINE_AA)
        text = f"{name} {track.friction:.2f} [{track.lower:.2f}, {track.upper:.2f}]"
        label(canvas, text, (x, 30), 0.6, colour)
        x += cv2.getTextSize(text, FONT, 0.6, 2)[0][0] + 30


def _label(canvas: np.ndarray, text: str, origin: tuple[int, int], size: float) -> None:
    cv2.putText(canvas, text, origin, FONT, size, BLACK, 4, cv2.LINE_AA)
    cv2.putText(canvas, text, origin, FONT, size, WHITE, 1, cv2.LINE_AA)


MAX_NAME_BYTES = 200  # a file name is at most 255 bytes; room for the hash and ".jpg"


def render_file_names(names: Iterable[str]) -> dict[str, str]:
    """A picture file name for each input name, never the same for two inputs.

    The readable name is the input's path flattened (its parts joined by "__", escaped
    as in the results, ".jpg" added). Where two inputs flatten to the same name (a/b.jpg
    and a__b.jpg, ../x.jpg and x.jpg, names that differ only in case, which a
    case-insensitive disk holds as one file) or the name is too long for a file, each of
    them gets a hash of its full input name as well.
    """
    names = list(names)
    flat = {name: _flat_name(name) for name in names}
    counts = Counter(name.casefold() for name in flat.values())
    chosen = {
        name: (
            file
            if counts[file.casefold()] == 1 and len(os.fsencode(file)) <= MAX_NAME_BYTES
            else _hashed(file, name, 12)
        )
        for name, file in flat.items()
    }
    if len({file.casefold() for file in chosen.values()}) < len(chosen):  # a hashed name met a plain one
        chosen = {name: _hashed(file, name, 64) for name, file in flat.items()}
    return chosen


def _flat_name(name: str) -> str:
    parts = [part for part in Path(name).parts if part not in ("/", ".", "..")]
    return escape_text("__".join(parts) or "frame").replace(":", "_") + ".jpg"


def _hashed(file: str, name: str, digits: int) -> str:
    digest = hashlib.sha256(name.encode("utf-8", "surrogateescape")).hexdigest()[:digits]
    stem = file[: -len(".jpg")]
    while len(os.fsencode(stem)) > MAX_NAME_BYTES - digits:
        stem = stem[:-1]
    return f"{stem}-{digest}.jpg"


def render_path(folder: Path, name: str) -> Path:
    """Where the picture of input `name` goes when it is rendered alone (see render_file_names)."""
    return Path(folder) / render_file_names([name])[name]


def write_render(
    folder: Path,
    name: str,
    picture: np.ndarray,
    file_name: str | None = None,
    inputs: frozenset[tuple[int, int]] = frozenset(),
) -> Path:
    """Write the picture of input `name` as `file_name` in `folder` (default: render_path's).

    The file is replaced atomically and only if it is a regular file; OSError when it is
    one of `inputs` (their device and inode numbers), which a render never overwrites.
    """
    path = Path(folder) / file_name if file_name is not None else render_path(folder, name)
    ok, encoded = cv2.imencode(".jpg", picture, [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:
        raise OSError(f"could not encode the render of {name}")
    if inputs:
        try:
            status = os.stat(path)
        except OSError:
            status = None
        if status is not None and (status.st_dev, status.st_ino) in inputs:
            raise OSError(f"{path} is one of the inputs; a render never replaces an input")
    with replacing(path, sync=False) as file:
        file.write(encoded.tobytes())
    return path
