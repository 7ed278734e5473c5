"""The int8 activation frames: a labels CSV or a folder of images, made into BEVs like at run time.

The frames are split once, by a seeded shuffle, into the activation part (whose
activations set the int8 ranges) and a held-out part (the drift check). With a camera
calibration, full frames go through its BevWarp, the runtime's warp; without one, the
images are taken as BEVs (siwnet.labelled.bev_source). A labels CSV gives the held-out frames' friction labels,
so the drift check can compare MAE; a folder has none. The held-out frames can also be a set of
their own (`--held-out-frames`); either way, the int8 gate (siwnet.export.drift) needs to know
which road state and lighting each shows, which a `metadata.jsonl` beside the labels CSV or
above the frames folder says (the layout `siwnet synth` writes: DIR/labels.csv,
DIR/metadata.jsonl, DIR/frames/).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siwnet.calibration.calibration import Calibration, FrameError
from siwnet.export import ExportError
from siwnet.export.drift import Conditions
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.distinct_frames import DuplicateFramesError, check_distinct
from siwnet.labelled.labels import read_labels
from siwnet.runtime.frames import IMAGE_SUFFIXES

HOLDOUT_FRACTION = 0.25
# Enough for stable min/max ranges and a p99; more only makes the export slower.
MAX_ACTIVATION_FRAMES = 200
# The gate needs at least 200 held-out frames (siwnet.export.drift); more give a tighter bound.
MAX_HOLDOUT_FRAMES = 600
METADATA_NAME = "metadata.jsonl"
MAX_METADATA_BYTES = 64 * 1024 * 1024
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
    holdout_conditions: Conditions | None = None  # None: no metadata says what the held-out frames show

    def describe(self) -> str:
        labels = "with labels" if self.holdout_friction is not None else "no labels"
        return (
            f"{len(self.activation_bevs)} activation and {len(self.holdout_bevs)} held-out distinct frames "
            f"from {self.source} ({labels})"
        )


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
            raise ExportError(f"int8 frame {path}: {error}") from None
    return np.stack(bevs)


def check_not_blank(bevs: np.ndarray, what: str) -> None:
    spread = bevs.reshape(len(bevs), -1).std(axis=1)
    blank = int(np.sum(spread < BLANK_PIXEL_STD))
    if blank * 2 >= len(bevs):
        raise ExportError(
            f"{what}: {blank} of {len(bevs)} activation frames are blank (one flat colour), so they cannot set the "
            "network's activation ranges; choose road frames like those the model will see"
        )


def frame_conditions(path: str | Path, images: list[Path]) -> Conditions | None:
    """Road state and lighting of each image from the metadata.jsonl of its data set (beside a labels
    CSV, or above a frames folder), None where there is no such file; ExportError for a bad one."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    candidates = [folder / METADATA_NAME, folder.parent / METADATA_NAME]
    metadata = next((c for c in candidates if c.is_file()), None)
    if metadata is None:
        return None
    if metadata.stat().st_size > MAX_METADATA_BYTES:
        raise ExportError(f"{metadata}: over {MAX_METADATA_BYTES // 2**20} MiB, not a frame metadata file")
    shown: dict[Path, tuple[str, str]] = {}
    for number, line in enumerate(metadata.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            shown[(metadata.parent / record["image"]).resolve()] = (
                str(record["road_state"]),
                str(record["lighting"]["kind"]),
            )
        except (ValueError, KeyError, TypeError):
            raise ExportError(
                f"{metadata}, line {number}: not a frame record with image, road_state and lighting.kind"
            ) from None
    missing = [str(image) for image in images if image.resolve() not in shown]
    if missing:
        raise ExportError(f"{metadata}: no record of {len(missing)} frame(s), e.g. {missing[0]}")
    pairs = [shown[image.resolve()] for image in images]
    return Conditions(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs))


def load_frames(
    path: str | Path, calibration: Calibration | None = None
) -> tuple[np.ndarray, np.ndarray | None, Conditions | None]:
    """(BEVs, friction labels or None, conditions or None) of every distinct frame of a labels CSV or folder."""
    images, friction = list_frames(path)
    try:
        check_distinct(images, f"int8 frames {path}")
    except DuplicateFramesError as error:
        raise ExportError(str(error)) from None
    return load_bevs(images, BevSource(calibration)), friction, frame_conditions(path, images)


def load_activation_frames(
    path: str | Path, calibration: Calibration | None = None, held_out: str | Path | None = None
) -> ActivationFrames:
    """BEVs for the activation ranges and for the drift check from a labels CSV or a folder of images,
    split once; with `held_out`, every frame of `path` sets the ranges (up to MAX_ACTIVATION_FRAMES)
    and the drift check runs on the frames of `held_out`."""
    if held_out is not None:
        images = list_frames(path)[0]
        try:
            check_distinct(images, f"int8 frames {path}")
        except DuplicateFramesError as error:
            raise ExportError(str(error)) from None
        chosen = np.sort(np.random.default_rng(SEED).permutation(len(images))[:MAX_ACTIVATION_FRAMES])
        activation_bevs = load_bevs([images[i] for i in chosen], BevSource(calibration))
        check_not_blank(activation_bevs, str(path))
        holdout_bevs, friction, conditions = load_frames(held_out, calibration)
        overlap = {p.resolve() for p in images} & {p.resolve() for p in list_frames(held_out)[0]}
        if overlap:
            raise ExportError(
                f"{held_out}: {len(overlap)} of its frames are activation frames too; held-out frames must be others"
            )
        return ActivationFrames(activation_bevs, holdout_bevs, friction, f"{path} and {held_out}", conditions)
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
    conditions = frame_conditions(path, [images[i] for i in holdout_index])
    return ActivationFrames(
        activation_bevs, holdout_bevs, None if friction is None else friction[holdout_index], str(path), conditions
    )
