"""A vehicle ahead, drawn into the undistorted image as flat 3-D faces projected by the camera.

It hides the road behind it; the same polygons go into a mask, from which the fraction
of the ROI it hides is measured.
"""

from __future__ import annotations

import cv2
import numpy as np

from siwnet.synth.lighting import Palette
from siwnet.synth.scene import VEHICLE_COLOURS, Vehicle
from siwnet.synth.view import CameraView

SUBPIXEL_BITS = 4


def draw_vehicle(
    image: np.ndarray,
    mask: np.ndarray,
    view: CameraView,
    vehicle: Vehicle,
    palette: Palette,
    exposure: float,
) -> None:
    """Draw `vehicle` into the BGR uint8 `image` and 255 into `mask` wherever it hides the road."""
    d, centre, half, height = vehicle.distance_m, vehicle.lateral_m, vehicle.width_m / 2, vehicle.height_m
    if view.depth(np.array([[d, centre, 0.0]]))[0] <= 0.5:
        return  # beside or behind the camera: not in view
    light = palette.ambient + palette.direct + palette.headlights * float(np.exp(-(((d - 12.0) / 11.0) ** 2)))
    dusk = palette.headlights > 0
    body = np.array(VEHICLE_COLOURS[vehicle.colour])
    left, right = centre + half, centre - half

    def rear(y0: float, y1: float, z0: float, z1: float) -> np.ndarray:
        return np.array([[d, y0, z0], [d, y1, z0], [d, y1, z1], [d, y0, z1]])

    faces: list[tuple[np.ndarray, np.ndarray]] = []
    # A side face shows when the camera is beside the vehicle's width.
    if right > 0:
        side_y = right
    elif left < 0:
        side_y = left
    else:
        side_y = None
    if side_y is not None:
        end = d + vehicle.length_m
        faces.append(
            (
                np.array(
                    [[d, side_y, 0.3], [end, side_y, 0.3], [end, side_y, 0.9 * height], [d, side_y, 0.9 * height]]
                ),
                body * 0.7 * light,
            )
        )
    wheel = 0.22
    for y in (left - 0.04, right + wheel + 0.04):
        faces.append((rear(y, y - wheel, 0.0, 0.5), np.array([0.04, 0.04, 0.04]) * light))
    faces.append((rear(left - 0.1, right + 0.1, 0.12, 0.35), np.array([0.05, 0.05, 0.05]) * light))  # underbody
    faces.append((rear(left, right, 0.3, 0.9 * height), body * light))
    faces.append(
        (
            np.array(
                [
                    [d, left - 0.12, 0.9 * height],
                    [d, right + 0.12, 0.9 * height],
                    [d, right + 0.25, height],
                    [d, left - 0.25, height],
                ]
            ),
            body * 0.85 * light,
        )
    )
    window = 0.1 + 0.25 * palette.reflection
    faces.append(
        (
            rear(left - 0.18, right + 0.18, 0.62 * height, 0.86 * height),
            np.array([window, window * 1.05, window * 1.12]) * min(light, 1.0),
        )
    )
    faces.append((rear(left, right, 0.3, 0.42), body * 0.55 * light))  # bumper
    faces.append((rear(centre + 0.26, centre - 0.26, 0.45, 0.57), np.array([0.85, 0.85, 0.82]) * light))  # plate
    tail = np.array([1.0, 0.28, 0.22]) * 1.4 if dusk else np.array([0.62, 0.06, 0.05]) * light
    for y in (left - 0.04, right + 0.26):
        faces.append((rear(y, y - 0.22, 0.50 * height, 0.60 * height), tail))

    for points, colour in faces:
        if np.any(view.depth(points) <= 0.1):
            continue
        pixels = np.round(view.project(points) * (1 << SUBPIXEL_BITS)).astype(np.int32)
        bgr = tuple(float(v) for v in np.clip(np.asarray(colour)[::-1] * exposure * 255.0, 0, 255))
        cv2.fillConvexPoly(image, pixels, bgr, lineType=cv2.LINE_AA, shift=SUBPIXEL_BITS)
        cv2.fillConvexPoly(mask, pixels, 255, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    if dusk:
        _glow(image, view, vehicle, height)


def _glow(image: np.ndarray, view: CameraView, vehicle: Vehicle, height: float) -> None:
    """Tail lights bloom in the dark: blur a patch around the rear and add it back."""
    d, half = vehicle.distance_m, vehicle.width_m / 2
    corners = view.project(
        np.array([[d, vehicle.lateral_m + half + 0.3, 0.0], [d, vehicle.lateral_m - half - 0.3, 1.2 * height]])
    )
    x0, y0 = np.floor(corners.min(axis=0)).astype(int)
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int)
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, image.shape[1]), min(y1, image.shape[0])
    if x1 - x0 < 4 or y1 - y0 < 4:
        return
    patch = image[y0:y1, x0:x1]
    red = patch[..., 2].astype(np.float32)
    bright = np.where(red > 200, red, 0).astype(np.float32)
    sigma = max(1.0, 0.04 * (x1 - x0))
    bloom = cv2.GaussianBlur(bright, (0, 0), sigma)
    glow = np.stack([bloom * 0.15, bloom * 0.25, bloom * 0.9], axis=-1)
    image[y0:y1, x0:x1] = np.clip(patch.astype(np.float32) + glow * 0.6, 0, 255).astype(np.uint8)
