"""The int8 activation frames: a labels CSV or a folder of images, made into BEVs like at run time.

The frames are split once, by a seeded shuffle, into the activation part (whose
activations set the int8 ranges) and a held-out part (the drift check). With a camera
calibration, full frames go through its BevWarp, the runtime's warp; without one, the
images are taken as BEVs (siwnet.labelled.bev_source). A labels CSV gives the held-out frames' friction labels,
so the drift check can compare MAE; a folder has none.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siwnet.calibration.calibration import Calibration, FrameError
from siwnet.export import ExportError
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.distinct_frames import DuplicateFramesError, check_distinct
from siwnet.labelled.labels import read_labels
from siwnet.runtime.frames import IMAGE_SUFFIXES

HOLDOUT_FRACTION = 0.25
# Enough for stable min/max ranges and a p99; more only makes the export slower.
MAX_ACTIVATION_FRAMES = 200
MAX_HOLDOUT_FRAMES = 200
# A BEV whose pixels vary less than this (standard deviation, 0-255) shows no road:
# black, blank or lens-capped frames, which would collapse the activation ranges.
BLANK_PIXEL_STD = 1.0
SEED = 0


@dataclass(frozen=True)
class ActivationFrames:
    activation_bevs: np.ndarray  # uint8 [N, S, S, 3]
    holdout_bevs: np.ndarray
    holdout_friction: np.ndarray | None  # labels of the held-out frames; None for a folder
    source: str

    def describe(self) -> str:
        labels = "with labels" if self.holdout_friction is not None else "no labels"
        return (f"{len(self.activation_bevs)} activation and {len(self.holdout_bevs)} held-out distinct frames "
                f"from {self.source} ({labels})")


def list_frames(path: str | Path) -> tuple[list[Path], np.ndarray | None]:
    """(image paths, friction labels or None) of a labels CSV or a folder of images."""
    path = Path(path)
    if path.is_dir():
        images = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not images:
            raise ExportError(f"{path}: no {', '.join(IMAGE_SUFFIXES)} images in this folder")
        return images, None
    if not path.exists():
        raise ExportError(f"{path}: no such labels CSV or image folder")
    labels = read_labels(path)  # LabelsError names every bad row
    return [f.image for f in labels.frames], np.array([f.friction for f in labels.frames], np.float64)


def split_indices(count: int, fraction: float = HOLDOUT_FRACTION, seed: int = SEED):
    """(activation indices, held-out indices), each capped, from one seeded shuffle."""
    if count < 2:
        raise ExportError(f"{count} frame(s): the int8 export needs at least 2 (activation and held-out)")
    order = np.random.default_rng(seed).permutation(count)
    held = min(max(1, round(count * fraction)), MAX_HOLDOUT_FRAMES, count - 1)
    return np.sort(order[held:][:MAX_ACTIVATION_FRAMES]), np.sort(order[:held])


def load_bevs(paths: list[Path], source: BevSource) -> np.ndarray:
    bevs = []
    for path in paths:
        try:
            bevs.append(source.load(path))
        except FrameError as error:
            raise ExportError(f"activation frame {path}: {error}") from None
    return np.stack(bevs)


def check_not_blank(bevs: np.ndarray, what: str) -> None:
    spread = bevs.reshape(len(bevs), -1).std(axis=1)
    blank = int(np.sum(spread < BLANK_PIXEL_STD))
    if blank * 2 >= len(bevs):
        raise ExportError(
            f"{what}: {blank} of {len(bevs)} activation frames are blank (one flat colour), so they cannot set the "
            "network's activation ranges; choose road frames like those the model will see"
        )


def load_activation_frames(path: str | Path, calibration: Calibration | None = None) -> ActivationFrames:
    """BEVs for the activation ranges and for the drift check from a labels CSV or a folder of images."""
    images, friction = list_frames(path)
    try:
        check_distinct(images, f"int8 frames {path}")
    except DuplicateFramesError as error:
        raise ExportError(str(error)) from None
    activation_index, holdout_index = split_indices(len(images))
    source = BevSource(calibration)
    activation_bevs = load_bevs([images[i] for i in activation_index], source)
    check_not_blank(activation_bevs, str(path))
    holdout_bevs = load_bevs([images[i] for i in holdout_index], source)
    return ActivationFrames(activation_bevs, holdout_bevs, None if friction is None else friction[holdout_index],
                            str(path))
