"""Training configuration: a YAML file whose defaults are the paper's recipe."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from siwnet.training.camera_augment import CameraAugment


class TrainingError(RuntimeError):
    """Training cannot start or continue; str() is one line."""


@dataclass
class Stage1:
    """Backbone + point head, MSE loss, SGD with step decay."""

    epochs: int = 60
    lr: float = 0.1
    momentum: float = 0.9
    weight_decay: float = 1e-3
    step_epochs: int = 20  # multiply the learning rate by `gamma` every this many epochs
    gamma: float = 0.1
    # Fine-tuning a model given as `init`: keep its BatchNorm statistics (a model read back from
    # ONNX has them folded into the convolutions, which batch statistics would undo).
    freeze_batch_norm: bool = False
    # Weight of a consistency term: the squared difference of the friction of two augmented views of one frame.
    consistency: float = 0.0


@dataclass
class Stage2:
    """PI head on the frozen backbone (eval mode), truncated-normal likelihood, Adam."""

    epochs: int = 60
    lr: float = 5e-4
    weight_decay: float = 1e-3
    dropout: float = 0.5  # on the 512 features, before the PI head
    # `siwnet train-sigma` (siwnet.training.sigma_head): the frames the head learns from (a
    # labels CSV the backbone never saw; empty: the training frames) and whether f_hat is an input.
    data: str = ""
    friction_input: bool = True
    # Degraded frames (fog, low light, heavy blur, drops, snow: augment.camera) with their true
    # labels, so that the interval widens where the picture degrades.
    degrade: bool = False


@dataclass
class Augment:
    hflip: bool = True
    rotation_deg: float = 4.0  # uniform in [-r, r]
    colour_jitter: float = 0.1  # brightness, contrast, saturation factors in [1 - j, 1 + j]
    camera: CameraAugment = field(default_factory=CameraAugment)  # on the frame, before the warp (off: the paper)


@dataclass
class TrainConfig:
    train: str = ""  # labels CSV (docs/training.md)
    val: str = ""  # labels CSV for per-epoch validation (optional)
    calib: str = ""  # camera file: warp full frames; empty: images are already BEVs
    out: str = "runs/siwnet"
    seed: int = 0
    batch_size: int = 32
    cache: bool = True  # keep the BEVs in memory (324 x 324 x 3 bytes each)
    trained_on: str = ""  # free text for the model metadata; default: the CSV names
    init: str = ""  # start from this checkpoint or float ONNX model (fine-tuning); empty: from scratch
    stage1: Stage1 = field(default_factory=Stage1)
    stage2: Stage2 = field(default_factory=Stage2)
    augment: Augment = field(default_factory=Augment)


def _build(cls, values: dict, where: str):
    if not isinstance(values, dict):
        raise TrainingError(f"{where}: expected a mapping, found {type(values).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise TrainingError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    kwargs = {}
    for name, value in values.items():
        default = (
            known[name].default_factory()
            if known[name].default_factory is not dataclasses.MISSING
            else known[name].default
        )
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, f"{where}.{name}")
        elif isinstance(default, tuple):
            if (
                not isinstance(value, (list, tuple))
                or len(value) != len(default)
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            ):
                raise TrainingError(f"{where}.{name}: expected {len(default)} numbers [low, high], found {value!r}")
            kwargs[name] = tuple(type(d)(v) for d, v in zip(default, value))
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise TrainingError(f"{where}.{name}: expected true or false, found {value!r}")
            kwargs[name] = value
        elif isinstance(default, (int, float)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TrainingError(f"{where}.{name}: expected a number, found {value!r}")
            if isinstance(default, int) and not float(value).is_integer():
                raise TrainingError(f"{where}.{name}: expected a whole number, found {value!r}")
            kwargs[name] = type(default)(value)
        else:
            kwargs[name] = "" if value is None else str(value)
    return cls(**kwargs)


def load_config(path: str | Path) -> TrainConfig:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise TrainingError(f"{path}: cannot read ({error.strerror})") from None
    try:
        values = yaml.safe_load(text) or {}
    except yaml.YAMLError as error:
        raise TrainingError(f"{path}: not valid YAML ({str(error).splitlines()[0]})") from None
    config = _build(TrainConfig, values, str(path))
    # Data paths are relative to the config file, so a config travels with its data;
    # `out` is relative to the working folder, like any output option.
    for name in ("train", "val", "calib", "init"):
        value = getattr(config, name)
        if value and not Path(value).is_absolute():
            setattr(config, name, str((path.parent / value).resolve()))
    if config.stage2.data and not Path(config.stage2.data).is_absolute():
        config.stage2.data = str((path.parent / config.stage2.data).resolve())
    if config.batch_size < 1 or config.stage1.epochs < 0 or config.stage2.epochs < 0:
        raise TrainingError(f"{path}: batch_size must be >= 1 and epochs >= 0")
    camera = config.augment.camera
    if not (
        0.0 <= camera.p <= 1.0
        and 0.0 <= camera.p_degrade <= 1.0
        and 1 <= camera.jpeg_quality[0] <= camera.jpeg_quality[1] <= 100
        and 0 < camera.exposure[0] <= camera.exposure[1]
        and 0 < camera.gamma[0] <= camera.gamma[1]
        and min(camera.noise, camera.blur, camera.shake) >= 0
        and camera.blur <= 8
        and camera.shake <= 16
        and config.stage1.consistency >= 0
    ):
        raise TrainingError(
            f"{path}: augment.camera: probabilities in [0, 1], ranges [low, high] with 0 < low, "
            "JPEG quality 1-100, noise, blur (<= 8) and shake (<= 16) >= 0; stage1.consistency >= 0"
        )
    return config


def as_dict(config: TrainConfig) -> dict:
    return dataclasses.asdict(config)
