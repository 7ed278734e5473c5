"""Training data: labelled frames as BEV images, augmentation, and tensors for the model.

The BEVs are made by `siwnet.labelled.bev_source.BevSource`: with a calibration, full
frames are warped by the calibration's BevWarp (as the runtime does); without, images are
taken as already-cropped BEVs and resized to the model's input with cv2.INTER_AREA. A BEV
stays uint8 BGR HWC, what the ONNX graph receives; `bev_to_tensor` does in torch what the
graph does in its first nodes (BGR -> RGB, [0, 1], mean/std, CHW).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Protocol

import cv2
import numpy as np
import torch

from siwnet.calibration.calibration import Calibration, FrameError
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.labels import LabelledFrame
from siwnet.model_contract import INPUT_SIZE
from siwnet.runtime import frames as frame_files
from siwnet.training.camera_augment import RoiCrop


class AugmentSettings(Protocol):
    """What augmentation reads (siwnet.training.train_config.Augment has these)."""

    hflip: bool
    rotation_deg: float
    colour_jitter: float


class BevDataset(torch.utils.data.Dataset):
    """Labelled frames -> (BEV uint8 BGR HWC, friction target), optionally cached in memory.

    One cached BEV takes 324 * 324 * 3 bytes (315 kB): 1000 frames about 315 MB. With
    `crops` (the camera augmentations, which change the frame before the warp) the crop of
    the frame around the ROI is cached instead (RoiCrop; 1.6 MB on the bundled camera) and
    warped on every read, which gives the same BEV.
    """

    def __init__(
        self,
        frames: Sequence[LabelledFrame],
        calibration: Calibration | None = None,
        cache: bool = False,
        size: int = INPUT_SIZE,
        crops: bool = False,
    ):
        self.frames = list(frames)
        self.source = BevSource(calibration, size)
        self.cache = cache
        self._cached: dict[int, np.ndarray] = {}
        if crops and calibration is None:
            raise ValueError("augmentations of the frame before the warp need full frames and their calibration")
        self.roi = RoiCrop(calibration) if crops and calibration is not None else None

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> tuple[np.ndarray, np.float32]:
        return self.bev(index), np.float32(self.friction(index))

    def friction(self, index: int) -> float:
        return self.frames[index].friction

    def bev(self, index: int) -> np.ndarray:
        """The BEV of frame `index` (uint8 BGR, size x size x 3); cached arrays are read-only."""
        if self.roi is not None:
            return self.roi.warp(self.crop(index))
        return self._load(index, self.source.load)

    def crop(self, index: int) -> np.ndarray:
        """The crop of frame `index` around the ROI (RoiCrop), with `crops`; cached arrays are read-only."""
        if self.roi is None:
            raise ValueError("this data set keeps BEVs, not crops of the frames")
        roi = self.roi
        return self._load(index, lambda path: roi.cut(frame_files.decode_frame(frame_files.read_frame_bytes(path))))

    def _load(self, index: int, load) -> np.ndarray:
        cached = self._cached.get(index)
        if cached is not None:
            return cached
        frame = self.frames[index]
        try:
            image = load(frame.image)
        except (FrameError, ValueError) as error:
            raise FrameError(f"{frame.image} (labels line {frame.line}): {error}") from None
        if self.cache:
            image.setflags(write=False)  # shared between epochs: augmentation must copy
            self._cached[index] = image
        return image

    def preload(self, threads: int = 2) -> None:
        """Fill the cache now (decoding and warping release the GIL, so threads help)."""
        if not self.cache:
            return
        missing = [index for index in range(len(self)) if index not in self._cached]
        with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
            for _ in pool.map(self.bev if self.roi is None else self.crop, missing):
                pass


def bev_to_tensor(bev: np.ndarray | torch.Tensor, mean: Sequence[float], std: Sequence[float]) -> torch.Tensor:
    """uint8 BGR BEV(s), HWC or NHWC -> float32 RGB CHW / NCHW, normalised with the RGB mean/std
    (of [0, 1] pixels): the same arithmetic as the ONNX graph's preprocessing."""
    if isinstance(bev, np.ndarray):
        # torch warns on read-only arrays (cached BEVs are); a 315 kB copy is cheap.
        tensor = torch.from_numpy(np.array(bev, copy=not bev.flags.writeable or not bev.flags.c_contiguous))
    else:
        tensor = bev
    if tensor.dtype != torch.uint8 or tensor.shape[-1] != 3 or tensor.dim() not in (3, 4):
        raise ValueError(f"expected uint8 BGR images shaped HxWx3 or NxHxWx3, got {tuple(tensor.shape)} {tensor.dtype}")
    rgb = tensor.flip(-1).to(torch.float32) / 255.0
    mean_t = torch.tensor(list(mean), dtype=torch.float32)
    std_t = torch.tensor(list(std), dtype=torch.float32)
    normalised = (rgb - mean_t) / std_t
    return (
        normalised.permute(2, 0, 1).contiguous()
        if normalised.dim() == 3
        else normalised.permute(0, 3, 1, 2).contiguous()
    )


def augment_bev(bev: np.ndarray, rng: np.random.Generator, settings: AugmentSettings) -> np.ndarray:
    """A randomly flipped, rotated and colour-jittered copy of a uint8 BGR BEV.

    The paper's augmentation: horizontal flip (p = 0.5), rotation uniform in
    [-rotation_deg, rotation_deg], brightness, contrast and saturation factors uniform in
    [1 - colour_jitter, 1 + colour_jitter]. Always draws the same numbers from `rng`, so a
    run's random stream does not depend on which augmentations are switched on.
    """
    flip, angle_unit, brightness, contrast, saturation = rng.random(5)
    image = bev
    if settings.hflip and flip < 0.5:
        image = image[:, ::-1]
    if settings.rotation_deg > 0:
        angle = (2.0 * angle_unit - 1.0) * settings.rotation_deg
        height, width = image.shape[:2]
        matrix = cv2.getRotationMatrix2D(((width - 1) / 2.0, (height - 1) / 2.0), angle, 1.0)
        # Reflection keeps road texture in the corners instead of black wedges.
        image = cv2.warpAffine(
            np.ascontiguousarray(image),
            matrix,
            (width, height),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT_101,
        )
    if settings.colour_jitter > 0:
        jitter = settings.colour_jitter
        factors = [1.0 + (2.0 * u - 1.0) * jitter for u in (brightness, contrast, saturation)]
        image = jitter_colour(image, *factors)
    return np.ascontiguousarray(image)


def jitter_colour(bev: np.ndarray, brightness: float, contrast: float, saturation: float) -> np.ndarray:
    """Brightness (scale), contrast (blend with the mean grey) and saturation (blend with
    each pixel's grey), in that order, as torchvision's ColorJitter defines them."""
    image = bev.astype(np.float32) * brightness
    np.clip(image, 0, 255, out=image)
    grey_mean = float(_grey(image).mean())
    image = (image - grey_mean) * contrast + grey_mean
    np.clip(image, 0, 255, out=image)
    grey = _grey(image)[..., None]
    image = (image - grey) * saturation + grey
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def _grey(image_bgr: np.ndarray) -> np.ndarray:
    # ITU-R 601 luma, the weights torchvision's rgb_to_grayscale uses.
    return 0.114 * image_bgr[..., 0] + 0.587 * image_bgr[..., 1] + 0.299 * image_bgr[..., 2]


def channel_mean_std(
    dataset: BevDataset, limit: int | None = None
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """RGB mean and standard deviation of the data set's BEV pixels on [0, 1].

    `limit` caps the number of frames read (evenly spaced) for very large sets.
    """
    count = len(dataset)
    if count == 0:
        raise ValueError("no frames to compute the normalisation from")
    indices = range(count) if limit is None or limit >= count else np.linspace(0, count - 1, limit).round().astype(int)
    total = np.zeros(3, np.float64)
    squares = np.zeros(3, np.float64)
    pixels = 0
    for index in indices:
        bev = dataset.bev(int(index)).reshape(-1, 3).astype(np.float64) / 255.0
        total += bev.sum(axis=0)
        squares += (bev * bev).sum(axis=0)
        pixels += bev.shape[0]
    mean_bgr = total / pixels
    std_bgr = np.sqrt(np.maximum(squares / pixels - mean_bgr**2, 0.0))
    mean = tuple(float(v) for v in mean_bgr[::-1])
    std = tuple(float(max(v, 1e-6)) for v in std_bgr[::-1])
    return mean, std
