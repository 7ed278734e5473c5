"""Light in a synthetic scene: sky palettes, the sky picture above the road, the camera's tone curve."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Palette:
    """Colours (RGB, display units 0 ... 1 before exposure) and light levels of a lighting."""

    zenith: tuple[float, float, float]
    horizon: tuple[float, float, float]
    ambient: float  # diffuse light everywhere
    direct: float  # sunlight, blocked in shadows
    reflection: float  # brightness of the sky seen mirrored in wet or icy surfaces
    headlights: float  # the car's own low beams on the road ahead
    treeline: tuple[float, float, float]


PALETTES = {
    "overcast": Palette((0.74, 0.77, 0.81), (0.86, 0.87, 0.89), 1.0, 0.0, 0.85, 0.0, (0.20, 0.23, 0.22)),
    "sunny": Palette((0.30, 0.50, 0.86), (0.72, 0.81, 0.93), 0.52, 0.72, 1.0, 0.0, (0.14, 0.17, 0.14)),
    "dusk": Palette((0.05, 0.07, 0.15), (0.30, 0.27, 0.31), 0.30, 0.0, 0.25, 0.85, (0.05, 0.05, 0.06)),
}


def haze_colour(palette: Palette) -> np.ndarray:
    """The colour distant ground fades into (RGB float32)."""
    return np.array(palette.horizon, np.float32) * np.float32(min(1.0, palette.ambient + palette.direct))


def sky_image(
    width: int,
    height: int,
    horizon_rows: np.ndarray,
    palette: Palette,
    exposure: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """BGR uint8 picture of what lies beyond the road texture: sky, a treeline on the
    horizon and haze below it. `horizon_rows` gives the horizon's row in each column."""
    scale = height / 1024.0
    rows = np.arange(height, dtype=np.float32)[:, None]
    horizon = horizon_rows.astype(np.float32)[None, :]
    # Sky: horizon colour blending into zenith colour over about 600 rows (full size).
    above = np.clip((horizon - rows) * np.float32(1.0 / (600.0 * scale)), 0.0, 1.0)
    below = rows > horizon
    # Treeline: a band above the horizon with a ragged top (spruce tips).
    coarse = rng.random(max(2, width // 12), dtype=np.float32)
    ragged = cv2.resize(coarse[None, :], (width, 1), interpolation=cv2.INTER_LINEAR)[0]
    spikes = rng.random(width, dtype=np.float32)
    tree_height = (12.0 + 30.0 * ragged + 10.0 * spikes) * scale
    in_trees = (rows <= horizon + 1.0) & (rows >= horizon - tree_height[None, :])
    haze = haze_colour(palette)
    planes = []
    for channel in (2, 1, 0):  # BGR
        sky_low, sky_high = palette.horizon[channel], palette.zenith[channel]
        plane = np.float32(sky_low) + np.float32(sky_high - sky_low) * above
        # Distant trees fade into the haze.
        plane[in_trees] = 0.55 * palette.treeline[channel] + 0.45 * sky_low
        plane[below] = haze[channel]
        planes.append(plane)
    return cv2.convertScaleAbs(cv2.merge(planes), alpha=255.0 * exposure)


def tone_table(gamma: float, gain: float = 1.0) -> np.ndarray:
    """A 256-entry lookup table: the camera's tone curve and a small exposure change."""
    levels = np.arange(256, dtype=np.float64) / 255.0
    curve = np.clip(gain * levels, 0.0, 1.0) ** gamma
    return np.clip(np.round(curve * 255.0), 0, 255).astype(np.uint8)
