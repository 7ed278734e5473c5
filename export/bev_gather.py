"""The BEV warp of one calibration as data: per BEV pixel, the frame pixels it reads and their weights.

`siwnet bake` puts these tables into the ONNX graph (a Gather and integer arithmetic in
float32), so the baked BEV reproduces `BevWarp.warp` without OpenCV. Each sub-sample of a
BEV pixel reads its 2x2 frame neighbours (clamped at the border: BORDER_REPLICATE) and is

    sample = floor((sum_k weight_k * pixel_k + 2^14) / 2^15)

with integer weights summing to 2^15 (REMAP_BITS), exactly as OpenCV rounds:

- each sub-sample: OpenCV's own fixed-point bilinear table on BevWarp's CV_16SC2 remap
  tables (1/32 px positions, 15-bit weights: INTER_REMAP_COEF_BITS); bit-identical, with
  or without lens distortion.
- anti-aliased: sx x sy sub-samples per BEV pixel, then cv2.INTER_AREA on integer factors:
  (sum + 2) >> 2 for 2x2 (OpenCV's vector path), round-half-even of sum * float32(1/area)
  otherwise; bit-identical given the sub-samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from siwnet.calibration.calibration import Calibration
from siwnet.calibration.warp import BevWarp

REMAP_BITS = 15  # INTER_REMAP_COEF_BITS
REMAP_FRACTION_BITS = 5  # INTER_BITS: 1/32 px
NEIGHBOURS = ((0, 0), (0, 1), (1, 0), (1, 1))  # (dy, dx): p00, p01, p10, p11


@dataclass(frozen=True)
class BevGather:
    """Tables of one warp, for a frame of frame_size (W, H) and a BEV of bev_size (W, H).

    rows/columns: int64 [4, P, S] frame coordinates (already clamped) of the 2x2 neighbours
    of each of S sub-samples of each of P BEV pixels (row-major); weights: int64 [4, P, S].
    """

    frame_size: tuple[int, int]
    bev_size: tuple[int, int]
    supersample: tuple[int, int]
    rows: np.ndarray
    columns: np.ndarray
    weights: np.ndarray
    mode: str  # "pinhole" or "lens": whether the calibration has lens distortion
    antialias: bool

    @property
    def description(self) -> str:
        sx, sy = self.supersample
        return self.mode + (f", anti-aliased {sx}x{sy}" if self.antialias else "")

    def pixel_indices(self) -> np.ndarray:
        """int64 [4, P, S]: index of each neighbour in the frame flattened to H*W pixels."""
        return self.rows * self.frame_size[0] + self.columns

    def warp(self, frame: np.ndarray) -> np.ndarray:
        """The BEV of one BGR frame with these tables, in numpy (what the graph computes)."""
        width, height = self.frame_size
        flat = frame.reshape(height * width, 3).astype(np.int64)
        total = sum(flat[index] * weight[..., None] for index, weight in zip(self.pixel_indices(), self.weights))
        samples = (total + (1 << (REMAP_BITS - 1))) >> REMAP_BITS  # [P, S, 3]
        return area_average(samples, self.supersample).astype(np.uint8).reshape(self.bev_size[1], self.bev_size[0], 3)


def area_average(samples: np.ndarray, supersample: tuple[int, int]) -> np.ndarray:
    """cv2.INTER_AREA on integer factors of [P, S, C] integer sub-samples -> [P, C]."""
    sx, sy = supersample
    area = sx * sy
    if area == 1:
        return samples[:, 0]
    total = samples.sum(axis=1)
    if (sx, sy) == (2, 2):
        return (total + 2) >> 2
    return np.rint(total.astype(np.float32) * np.float32(1.0 / area)).astype(np.int64)


def bev_gather(calibration: Calibration, antialias: bool = False) -> BevGather:
    """The tables that reproduce BevWarp(calibration, antialias).warp."""
    warp = BevWarp(calibration, antialias=antialias)
    width, height = calibration.bev_size
    sx, sy = warp.supersample
    frame_width, frame_height = calibration.image_size
    positions = warp.map_xy.astype(np.int64)
    fraction = warp.map_fraction.astype(np.int64) & ((1 << 2 * REMAP_FRACTION_BITS) - 1)
    x0, y0 = positions[..., 0], positions[..., 1]
    weights = _remap_weight_table()[fraction]  # [H*sy, W*sx, 4]
    mode = "lens" if calibration.has_distortion else "pinhole"
    rows, columns, kept = [], [], []
    for k, (dy, dx) in enumerate(NEIGHBOURS):
        rows.append(np.clip(y0 + dy, 0, frame_height - 1))
        columns.append(np.clip(x0 + dx, 0, frame_width - 1))
        kept.append(weights[..., k])

    def per_bev_pixel(table: np.ndarray) -> np.ndarray:
        # [H*sy, W*sx] -> [H*W, sy*sx]: the sub-samples of one BEV pixel side by side.
        return table.reshape(height, sy, width, sx).transpose(0, 2, 1, 3).reshape(height * width, sy * sx)

    return BevGather(
        frame_size=(frame_width, frame_height),
        bev_size=(width, height),
        supersample=(sx, sy),
        rows=np.stack([per_bev_pixel(t) for t in rows]).astype(np.int64),
        columns=np.stack([per_bev_pixel(t) for t in columns]).astype(np.int64),
        weights=np.stack([per_bev_pixel(t) for t in kept]).astype(np.int64),
        mode=mode,
        antialias=bool(antialias),
    )


def _remap_weight_table() -> np.ndarray:
    """OpenCV's fixed-point bilinear table: [1024, 4] int64 weights for fraction (fy * 32 + fx)."""
    steps = 1 << REMAP_FRACTION_BITS
    scale = np.float32(1 << REMAP_BITS)
    t = np.arange(steps, dtype=np.float32) / np.float32(steps)
    axis = np.stack([np.float32(1) - t, t], axis=1)  # [32, 2]
    table = np.zeros((steps, steps, 4), np.int64)
    for fy in range(steps):
        for fx in range(steps):
            products = (axis[fy][:, None] * axis[fx][None, :]).astype(np.float32).ravel()
            weights = np.clip(np.rint(products * scale), -32768, 32767).astype(np.int64)
            # OpenCV moves the rounding error onto the largest (or smallest) weight.
            error = int(weights.sum()) - (1 << REMAP_BITS)
            if error < 0:
                weights[np.argmax(weights)] -= error
            elif error > 0:
                weights[np.argmin(weights)] -= error
            table[fy, fx] = weights
    return table.reshape(steps * steps, 4)
