"""The bird's-eye-view warp: one OpenCV call per frame, from fixed-point tables built once.

The tables map each BEV pixel to its frame position (through the lens when it distorts)
at 1/32 px, the fixed-point form cv2.remap interpolates with OpenCV's own integer
bilinear weights. Tables rather than cv2.warpPerspective for a pinhole camera too: on x86
the OpenCV wheels hand warpPerspective to Intel IPP, whose 8-bit rounding differs from
OpenCV's (by 1 on about 0.1% of values), so the same frame would give another BEV on an
Arm board. Integer tables give the same BEV on every CPU, and `siwnet bake` reproduces them
exactly in the ONNX graph; they cost about 0.2 ms more per frame than warpPerspective
(benchmarks/warp.py). The training side makes its BEV images
with this same class, so that training and deployment see identical inputs.

Anti-aliased mode: where the ROI is shrunk (the near edge of a typical ROI by 4-5x
across, 2-3x in depth), a single bilinear sample per BEV pixel aliases fine road
texture. This mode samples each BEV pixel on an sx x sy sub-grid and box-averages
(cv2.INTER_AREA on integer factors), with sx, sy from the near edge's sampling.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from siwnet.calibration.calibration import Calibration, FrameError
from siwnet.calibration.sampling import sampling_across_edges, sampling_at_edges

MAX_SUPERSAMPLE = 16
# Largest frame-pixel step between sub-samples that the automatic choice allows. On the
# SeeingThroughFog ROI (near edge 4.5 px across, 3.1 px in depth per BEV pixel) this
# gives 2x2 sub-samples; 3x2 adds about 1 dB PSNR at several times the cost (benchmarks/warp.py).
MAX_SUBSAMPLE_STEP_PX = 2.5


def supersampling_for(calibration: Calibration) -> tuple[int, int]:
    """Sub-samples per BEV pixel (across, in depth) so that no sub-sample step exceeds
    MAX_SUBSAMPLE_STEP_PX frame pixels at the near edge, where the ROI is shrunk most."""
    along, _ = sampling_at_edges(calibration)
    across, _ = sampling_across_edges(calibration)

    def factor(sampling: float) -> int:
        return int(min(8, max(1, math.ceil(sampling / MAX_SUBSAMPLE_STEP_PX))))

    return factor(along), factor(across)


class BevWarp:
    """Warp frames of one calibration to its BEV; build once, call `warp` per frame.

    Not thread-safe in anti-aliased mode (one internal buffer): use one per thread.
    """

    def __init__(self, calibration: Calibration, antialias: bool = False, supersample: tuple[int, int] | None = None):
        self.calibration = calibration
        self.antialias = bool(antialias)
        self.bev_size = tuple(calibration.bev_size)
        self.frame_size = calibration.image_size
        if self.antialias:
            self.supersample = tuple(supersample) if supersample is not None else supersampling_for(calibration)
            if not all(isinstance(s, int) and 1 <= s <= MAX_SUPERSAMPLE for s in self.supersample):
                raise ValueError(f"supersample {supersample!r}: expected two integers from 1 to {MAX_SUPERSAMPLE}")
        else:
            self.supersample = (1, 1)
        sx, sy = self.supersample
        width, height = self.bev_size
        # Sub-sample centres of BEV pixel (j, i): j + (a + 0.5)/sx - 0.5, a = 0 .. sx-1.
        columns = (np.arange(width * sx, dtype=np.float64) + 0.5) / sx - 0.5
        rows = (np.arange(height * sy, dtype=np.float64) + 0.5) / sy - 0.5
        grid_x, grid_y = np.meshgrid(columns, rows)
        frame_points = calibration.frame_from_bev_points(np.stack([grid_x.ravel(), grid_y.ravel()], axis=1))
        map_x = frame_points[:, 0].reshape(grid_x.shape).astype(np.float32)
        map_y = frame_points[:, 1].reshape(grid_x.shape).astype(np.float32)
        # map_xy: int16 (x, y) of the top-left neighbour; map_fraction: its (fy * 32 + fx) at 1/32 px.
        self.map_xy, self.map_fraction = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        self._supersampled = np.empty((height * sy, width * sx, 3), np.uint8) if self.antialias else None

    def _sample(self, frame: np.ndarray, dst: np.ndarray) -> None:
        cv2.remap(frame, self.map_xy, self.map_fraction, cv2.INTER_LINEAR, dst=dst, borderMode=cv2.BORDER_REPLICATE)

    def check_frame(self, frame: object) -> None:
        """Raise FrameError unless `frame` suits this calibration."""
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            got = (
                f"{frame.dtype} array of shape {frame.shape}" if isinstance(frame, np.ndarray) else type(frame).__name__
            )
            raise FrameError(f"frame is a {got}; expected an H x W x 3 uint8 BGR image")
        height, width = frame.shape[:2]
        if (width, height) != self.frame_size:
            raise FrameError(
                f"frame is {width}x{height} but the calibration is for {self.frame_size[0]}x{self.frame_size[1]}; "
                "use the calibration of this camera (frames are never resized)"
            )

    def warp(self, frame: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """BEV (height x width x 3 uint8) of one raw BGR frame, written into `out` if given."""
        self.check_frame(frame)
        width, height = self.bev_size
        if out is None:
            out = np.empty((height, width, 3), np.uint8)
        elif not (
            isinstance(out, np.ndarray)
            and out.shape == (height, width, 3)
            and out.dtype == np.uint8
            and out.flags.c_contiguous
        ):
            raise ValueError(f"out must be a C-contiguous {height}x{width}x3 uint8 array for this BEV")
        if self._supersampled is None:  # not anti-aliased
            self._sample(frame, out)
            return out
        self._sample(frame, self._supersampled)
        cv2.resize(self._supersampled, (width, height), dst=out, interpolation=cv2.INTER_AREA)
        return out


def resize_bev_image(image: np.ndarray, size: int) -> np.ndarray:
    """An image that already is a BEV (a pre-cut data set) at the model's size x size.

    An image of that size is returned as it is; any other is resized with cv2.INTER_AREA,
    which, when it shrinks, averages the source pixels that each output pixel covers. The
    reference implementation resizes its crops with PIL's bilinear filter, which when
    shrinking also averages over each output pixel's footprint (its filter widens with the
    scale). INTER_AREA is the OpenCV choice closest to that; cv2.INTER_LINEAR would read
    only the 2x2 nearest pixels and alias fine road texture. The pixels are close to the
    reference's, not equal to them (a box where PIL weighs with a triangle). The same
    function serves training, evaluation and the runtime, so a model sees the same BEVs in
    all three.
    """
    if image.shape[:2] == (size, size):
        return image
    return cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)
