"""Smooth random fields for road textures: value noise upsampled with OpenCV, and masks
thresholded from it to cover a chosen fraction of an area."""

from __future__ import annotations

import cv2
import numpy as np


def value_noise(rng: np.random.Generator, shape: tuple[int, int], cell: tuple[float, float]) -> np.ndarray:
    """A smooth field in about [0, 1] of `shape` (rows, cols) whose features are `cell`
    (rows, cols) texels across: random values on a coarse lattice, cubic-upsampled."""
    rows, cols = shape
    lattice = (max(2, int(np.ceil(rows / max(cell[0], 1.0))) + 1), max(2, int(np.ceil(cols / max(cell[1], 1.0))) + 1))
    coarse = rng.random(lattice, dtype=np.float32)
    field = cv2.resize(coarse, (cols, rows), interpolation=cv2.INTER_CUBIC)
    return np.clip(field, 0.0, 1.0, out=field)


def fractal_noise(
    rng: np.random.Generator, shape: tuple[int, int], cell: tuple[float, float], octaves: int = 3
) -> np.ndarray:
    """Value noise summed over octaves (each half the size, half the weight), rescaled to [0, 1]."""
    total = np.zeros(shape, dtype=np.float32)
    weight_sum = 0.0
    weight = 1.0
    for octave in range(octaves):
        scale = 2.0**octave
        total += weight * value_noise(rng, shape, (cell[0] / scale, cell[1] / scale))
        weight_sum += weight
        weight *= 0.5
    total /= weight_sum
    low, high = float(total.min()), float(total.max())
    if high > low:
        total -= low
        total *= 1.0 / (high - low)
    return total


def coverage_mask(
    field: np.ndarray, fraction: float, softness: float = 0.04, within: np.ndarray | None = None
) -> np.ndarray:
    """A soft 0 ... 1 mask that is 1 where `field` is in its top `fraction` (measured over
    `within` > 0.5 when given), with a smooth edge `softness` wide in field units."""
    if fraction <= 0.0:
        return np.zeros_like(field)
    if fraction >= 1.0:
        return np.ones_like(field)
    sample = field[within > 0.5] if within is not None else field
    if sample.size == 0:
        return np.zeros_like(field)
    # A strided sample keeps the quantile cheap on a million texels.
    step = max(1, sample.size // 40000)
    threshold = float(np.quantile(sample.ravel()[::step], 1.0 - fraction))
    return smoothstep(threshold - softness, threshold + softness, field)


def smoothstep(low: float, high: float, values: np.ndarray) -> np.ndarray:
    t = values - np.float32(low)
    t *= np.float32(1.0 / max(high - low, 1e-6))
    np.clip(t, 0.0, 1.0, out=t)
    result = np.float32(3.0) - np.float32(2.0) * t
    result *= t
    result *= t
    return result
