"""Camera augmentations on the frame before the warp: what the camera and its encoder change, learnt as noise.

The runtime reads the road through a fixed warp of the full frame, so a camera's changes
(exposure, tone curve, sensor noise, focus, shake on the mount, JPEG) reach the model
through that warp: they are applied here to the frame, not to the BEV, with the corruption
functions of `siwnet robustness` (siwnet.labelled.corruptions). For speed they are applied
to a crop of the frame around the ROI (RoiCrop: the pixels the warp reads, a margin wider
than any kernel, on the 16-pixel block grid), which gives the ROI the pixels of the same
change made to the full frame; the crop is then warped with the runtime's own fixed-point
tables, so a crop with no change gives the runtime's BEV exactly.

Two sets, each drawn per frame from its own generator:
- camera (stage 1, and stage 2): each change with probability `p`, at a severity drawn in
  its range: the benign changes a friction must not move for;
- degrade (stage 2 only, `stage2.degrade`): with probability `p_degrade` one of fog, low
  light, heavy blur, drops or snow on the glass, kept with the frame's true label, so that
  the sigma head learns to widen the interval where the picture degrades.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from siwnet.calibration.calibration import Calibration
from siwnet.calibration.warp import BevWarp
from siwnet.labelled import corruptions
from siwnet.labelled.corruptions import Corruption

BLOCK = 16  # JPEG MCU (4:2:0) and H.264 macroblock
MARGIN = 48  # px around the warp's samples: more than 3 sigma of the widest blur below, and the shake


@dataclass
class CameraAugment:
    """Settings of the camera augmentations (the training config's `augment.camera`)."""

    enabled: bool = False  # false: the paper's recipe
    p: float = 0.5  # probability of each change
    jpeg_quality: tuple[int, int] = (25, 95)
    exposure: tuple[float, float] = (0.7, 1.3)  # gain in linear light, drawn log-uniform
    gamma: tuple[float, float] = (0.8, 1.25)  # drawn log-uniform
    noise: float = 4.0  # sigma up to this, 8-bit levels
    blur: float = 1.5  # Gaussian sigma up to this, px (half the time a motion streak of 2x this length instead)
    shake: float = 3.0  # px
    p_degrade: float = 0.5  # stage 2 with `stage2.degrade`: probability of one degradation


class RoiCrop:
    """The part of a camera's frames that its warp reads, and the warp of that part alone."""

    def __init__(self, calibration: Calibration):
        warp = BevWarp(calibration)
        width, height = calibration.image_size
        xs, ys = warp.map_xy[..., 0], warp.map_xy[..., 1]
        x0 = max(0, (int(xs.min()) - MARGIN) // BLOCK * BLOCK)
        y0 = max(0, (int(ys.min()) - MARGIN) // BLOCK * BLOCK)
        x1 = min(width, -(-(int(xs.max()) + 2 + MARGIN) // BLOCK) * BLOCK)
        y1 = min(height, -(-(int(ys.max()) + 2 + MARGIN) // BLOCK) * BLOCK)
        self.origin = (x0, y0)
        self.frame_size = (width, height)
        self.box = (slice(y0, y1 - (y1 - y0) % 2), slice(x0, x1 - (x1 - x0) % 2))
        self.map_xy = (warp.map_xy - np.array([x0, y0], np.int16)).astype(np.int16)
        self.map_fraction = warp.map_fraction
        self.bev_size = warp.bev_size

    def cut(self, frame: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(frame[self.box])

    def warp(self, crop: np.ndarray) -> np.ndarray:
        """The BEV of a crop, the runtime's fixed-point bilinear remap (identical to BevWarp on the full frame)."""
        width, height = self.bev_size
        out = np.empty((height, width, 3), np.uint8)
        cv2.remap(crop, self.map_xy, self.map_fraction, cv2.INTER_LINEAR, dst=out, borderMode=cv2.BORDER_REPLICATE)
        return out


def _log_uniform(u: float, low: float, high: float) -> float:
    return math.exp(math.log(low) + u * (math.log(high) - math.log(low)))


def camera_changes(rng: np.random.Generator, settings: CameraAugment) -> list[Corruption]:
    """This frame's changes, in the order a camera makes them: mount, optics, gain, sensor, tone curve, encoder.

    Always draws the same numbers, whichever changes are chosen.
    """
    use = rng.random(6) < settings.p
    u = rng.random(7)
    chosen = []
    if use[0] and settings.shake > 0:
        chosen.append(Corruption("shake", settings.shake * u[0]))
    if use[1] and settings.blur > 0:
        chosen.append(
            Corruption("blur", settings.blur * u[1])
            if u[6] < 0.5
            else Corruption("motion", 1.0 + 2.0 * settings.blur * u[1])
        )
    if use[2]:
        chosen.append(Corruption("exposure", _log_uniform(u[2], *settings.exposure)))
    if use[3] and settings.noise > 0:
        chosen.append(Corruption("noise", settings.noise * u[3]))
    if use[4]:
        chosen.append(Corruption("gamma", _log_uniform(u[4], *settings.gamma)))
    if use[5]:
        low, high = settings.jpeg_quality
        chosen.append(Corruption("jpeg", round(low + (high - low) * u[5])))
    return chosen


DEGRADATIONS = (
    ("fog", 0.3, 0.85),
    ("low-light", 0.1, 0.5),
    ("blur", 2.0, 4.5),
    ("drops", 0.05, 0.3),
    ("snow", 0.05, 0.3),
)


def degradation(rng: np.random.Generator, settings: CameraAugment) -> Corruption | None:
    """Stage 2: one degradation of the picture (or none), at a severity drawn in its range."""
    use, which, u = rng.random(3)
    if use >= settings.p_degrade:
        return None
    kind, low, high = DEGRADATIONS[int(which * len(DEGRADATIONS))]
    return Corruption(kind, low + (high - low) * u)


def augment_crop(
    crop: np.ndarray, roi: RoiCrop, rng: np.random.Generator, settings: CameraAugment, degrade: bool = False
) -> np.ndarray:
    """A changed copy of an ROI crop (a degradation first, where asked: it is in the scene, the camera's
    changes after)."""
    changes = camera_changes(rng, settings)
    worse = degradation(rng, settings) if degrade else None
    if worse is not None:
        changes.insert(0, worse)
    for change in changes:
        crop = corruptions.corrupt(crop, change, rng, roi.origin, roi.frame_size)
    return crop
