"""The ONNX model contract (format version 1): the one place that defines it.

The export writes `contract_metadata()` into every model; the runtime checks a session
with `read_contract()`. The model file describes itself: input size, normalisation,
interval level and grip range live in its metadata, and the runtime reads them instead
of assuming them. Any ONNX file that does not follow the contract is refused in one line.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any

FORMAT_VERSION = "1"
INPUT_NAME = "bev"
INPUT_SIZE = 324  # BEV side in pixels
CHANNEL_ORDER = "BGR"  # what OpenCV decodes; the graph reorders to RGB itself
OUTPUT_NAMES = ("friction", "sigma", "lower", "upper")
# The optical road sensor's grip factor range; friction f = (grip - low) / (high - low).
GRIP_RANGE = (0.09, 0.82)
DEFAULT_INTERVAL_LEVEL = 0.9

# The metadata_props keys of a model of this format.
FORMAT_KEY = "siwnet.format"
INPUT_SIZE_KEY = "siwnet.input_size"
CHANNEL_ORDER_KEY = "siwnet.channel_order"
MEAN_KEY = "siwnet.mean"  # per RGB channel, of pixels in [0, 1]
STD_KEY = "siwnet.std"
INTERVAL_LEVEL_KEY = "siwnet.interval_level"
SIGMA_SCALE_KEY = "siwnet.sigma_scale"  # the conformal scale the graph applies to sigma
GRIP_RANGE_KEY = "siwnet.grip_range"
# How the network is quantised: "none", "int8-qdq" (U8S8) or "int8-qdq-s8s8" (S8S8).
QUANTIZATION_KEY = "siwnet.quantization"
WEIGHTS_SHA256_KEY = "siwnet.weights_sha256"
TRAINED_ON_KEY = "siwnet.trained_on"
# The oldest onnxruntime release ("1.15") known to open the file (siwnet.onnx_versions); informative.
MIN_ONNXRUNTIME_KEY = "siwnet.min_onnxruntime"
# What the runtime itself needs; the other metadata keys are informative.
REQUIRED_METADATA = (FORMAT_KEY, INPUT_SIZE_KEY, CHANNEL_ORDER_KEY, INTERVAL_LEVEL_KEY, GRIP_RANGE_KEY)


def friction_from_grip(grip, grip_range: tuple[float, float] = GRIP_RANGE):
    """Friction factor(s) in [0, 1] for the optical road sensor's grip factor(s)."""
    low, high = grip_range
    return (grip - low) / (high - low)


def grip_from_friction(friction: Any, grip_range: tuple[float, float] = GRIP_RANGE) -> Any:
    """Grip factor(s) of the optical road sensor for friction factor(s) in [0, 1]."""
    low, high = grip_range
    return low + friction * (high - low)


def contract_metadata(
    mean, std, interval_level: float, sigma_scale: float, quantization: str, weights_sha256: str, trained_on: str
) -> dict[str, str]:
    """The metadata_props of a model of this format (mean and std per RGB channel)."""
    return {
        FORMAT_KEY: FORMAT_VERSION,
        INPUT_SIZE_KEY: str(INPUT_SIZE),
        CHANNEL_ORDER_KEY: CHANNEL_ORDER,
        MEAN_KEY: ",".join(f"{v:.8g}" for v in mean),
        STD_KEY: ",".join(f"{v:.8g}" for v in std),
        INTERVAL_LEVEL_KEY: f"{interval_level:g}",
        SIGMA_SCALE_KEY: f"{sigma_scale:.8g}",
        GRIP_RANGE_KEY: ",".join(f"{v:g}" for v in GRIP_RANGE),
        QUANTIZATION_KEY: quantization,
        WEIGHTS_SHA256_KEY: weights_sha256,
        TRAINED_ON_KEY: trained_on,
    }


class ModelContractError(ValueError):
    """An ONNX file that is not a SIWNet model of a supported format version."""


class ModelOutputError(ValueError):
    """A model run whose outputs break the contract for the whole batch (e.g. a wrong shape)."""


@dataclass(frozen=True)
class ModelContract:
    """What a conforming model says about itself."""

    input_size: int
    channel_order: str
    interval_level: float
    sigma_scale: float
    grip_range: tuple[float, float]
    quantization: str
    weights_sha256: str
    trained_on: str

    def grip_from_friction(self, friction: Any) -> Any:  # a float or an array, as given
        """Grip factor(s) for friction factor(s), on this model's grip range."""
        return grip_from_friction(friction, self.grip_range)


def read_contract(session, model_name: str = "model") -> ModelContract:
    """Check an onnxruntime InferenceSession against the contract and return its metadata.

    model_name is used in messages (e.g. the file path).
    """
    side = check_input(session, model_name)
    check_outputs(session, model_name)
    return read_metadata(session.get_modelmeta().custom_metadata_map, side, model_name)


def check_input(session, model_name: str = "model") -> int:
    """The session's one input must be uint8 BGR pixels named INPUT_NAME, [N, S, S, 3]; returns S."""
    inputs = session.get_inputs()
    if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
        names = ", ".join(repr(i.name) for i in inputs) or "none"
        raise ModelContractError(
            f"{model_name}: not a SIWNet model: expected one input named {INPUT_NAME!r}, found {names}"
        )
    bev = inputs[0]
    if bev.type != "tensor(uint8)":
        raise ModelContractError(
            f"{model_name}: input {INPUT_NAME!r} is {bev.type}, the contract needs tensor(uint8) "
            "(BGR pixels, the model normalises them itself); re-export the model"
        )
    shape = list(bev.shape)
    if len(shape) != 4 or shape[3] != 3 or not isinstance(shape[1], int) or shape[1] != shape[2]:
        raise ModelContractError(
            f"{model_name}: input {INPUT_NAME!r} has shape {shape}, the contract needs [N, S, S, 3] (NHWC)"
        )
    if isinstance(shape[0], int) and shape[0] != 1:
        # A fixed batch other than 1 cannot serve single frames.
        raise ModelContractError(f"{model_name}: input batch is fixed to {shape[0]}; export with a dynamic batch")
    return shape[1]


def check_outputs(session, model_name: str = "model") -> None:
    """The session must have every one of OUTPUT_NAMES, each float32 of shape [N]."""
    outputs = {o.name: o for o in session.get_outputs()}
    missing = [name for name in OUTPUT_NAMES if name not in outputs]
    if missing:
        raise ModelContractError(
            f"{model_name}: not a SIWNet model: missing output(s) {', '.join(missing)} "
            f"(needs {', '.join(OUTPUT_NAMES)})"
        )
    for name in OUTPUT_NAMES:
        if outputs[name].type != "tensor(float)" or len(outputs[name].shape) != 1:
            raise ModelContractError(
                f"{model_name}: output {name!r} is {outputs[name].type} of shape {outputs[name].shape}, "
                "the contract needs float32 of shape [N]"
            )


def check_format(metadata: dict[str, str], model_name: str = "model") -> None:
    """The metadata must be of FORMAT_VERSION and hold every key of REQUIRED_METADATA."""
    if FORMAT_KEY not in metadata:
        raise ModelContractError(
            f"{model_name}: no SIWNet metadata ({FORMAT_KEY} missing): export it with `siwnet export`"
        )
    if metadata[FORMAT_KEY] != FORMAT_VERSION:
        raise ModelContractError(
            f"{model_name}: model format {_shown(metadata[FORMAT_KEY])} is not supported by this runtime "
            f"(supports {FORMAT_VERSION!r}); use a matching runtime or re-export the model"
        )
    absent = [key for key in REQUIRED_METADATA if key not in metadata]
    if absent:
        raise ModelContractError(f"{model_name}: metadata incomplete, missing {', '.join(absent)}")


def read_metadata(metadata: dict[str, str], input_side: int, model_name: str = "model") -> ModelContract:
    """The ModelContract a model's metadata describes, checked: its format, its input size
    against the graph's input side, and every value the runtime relies on."""
    check_format(metadata, model_name)
    input_size = _number(metadata, INPUT_SIZE_KEY, int, model_name)
    if input_size != input_side:
        raise ModelContractError(
            f"{model_name}: metadata says input size {input_size} but the input is {input_side}x{input_side}"
        )
    if metadata[CHANNEL_ORDER_KEY] != CHANNEL_ORDER:
        raise ModelContractError(
            f"{model_name}: channel order {_shown(metadata[CHANNEL_ORDER_KEY])}; this runtime feeds {CHANNEL_ORDER}"
        )
    grip_range = _numbers(metadata, GRIP_RANGE_KEY, 2, model_name)
    if not grip_range[0] < grip_range[1]:
        raise ModelContractError(
            f"{model_name}: metadata {GRIP_RANGE_KEY}={_shown(metadata[GRIP_RANGE_KEY])} is not increasing; "
            "expected low,high with low < high (the optical sensor's grip factors for friction 0 and 1)"
        )
    level = _number(metadata, INTERVAL_LEVEL_KEY, float, model_name)
    if not 0.0 < level < 1.0:
        raise ModelContractError(f"{model_name}: interval level {level} is not in (0, 1)")
    sigma_scale = _number(metadata, SIGMA_SCALE_KEY, float, model_name) if SIGMA_SCALE_KEY in metadata else 1.0
    if not sigma_scale > 0.0:
        raise ModelContractError(f"{model_name}: metadata {SIGMA_SCALE_KEY}={sigma_scale:g} is not positive")
    # Informative, but a model that records non-finite normalisation was made from a broken checkpoint.
    for key in (MEAN_KEY, STD_KEY):
        if key in metadata:
            values = _numbers(metadata, key, 3, model_name)
            if key == STD_KEY and not min(values) > 0.0:
                raise ModelContractError(f"{model_name}: metadata {key}={_shown(metadata[key])} must be positive")
    return ModelContract(
        input_size=input_size,
        channel_order=CHANNEL_ORDER,
        interval_level=level,
        sigma_scale=sigma_scale,
        grip_range=(grip_range[0], grip_range[1]),
        quantization=metadata.get(QUANTIZATION_KEY, "unknown"),
        weights_sha256=metadata.get(WEIGHTS_SHA256_KEY, ""),
        trained_on=metadata.get(TRAINED_ON_KEY, ""),
    )


def check_output_shapes(outputs, batch: int) -> None:
    """Every output of a run on `batch` frames must have shape [batch]; ModelOutputError otherwise.

    A longer or shorter output cannot be matched to the frames, so the whole batch fails.
    """
    for name, output in zip(OUTPUT_NAMES, outputs):
        shape = tuple(getattr(output, "shape", ()))
        if shape != (batch,):
            raise ModelOutputError(
                f"the model broke its contract: output {name!r} has shape {list(shape)} for a batch of {batch} "
                f"frames (needs [{batch}]); no result of this batch can be used"
            )


def output_problem(friction: float, sigma: float, lower: float, upper: float) -> str | None:
    """Why one frame's outputs cannot be used, or None when they keep the contract:
    all finite, sigma > 0 and 0 <= lower <= friction <= upper <= 1."""
    if not all(math.isfinite(v) for v in (friction, sigma, lower, upper)):
        return "the model returned a non-finite value (NaN or inf); this result cannot be used"
    if not 0.0 <= friction <= 1.0:
        return f"the model returned friction {friction:.6g}, outside [0, 1]; this result cannot be used"
    if not sigma > 0.0:
        return f"the model returned sigma {sigma:.6g}; the contract needs sigma > 0; this result cannot be used"
    if not 0.0 <= lower <= friction <= upper <= 1.0:
        return (
            f"the model returned the interval [{lower:.6g}, {upper:.6g}] around friction {friction:.6g}; the "
            "contract needs 0 <= lower <= friction <= upper <= 1; this result cannot be used"
        )
    return None


def _shown(text: str, limit: int = 60) -> str:
    """A metadata value for a message, cut short: a hostile model may store megabytes there."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text)} characters)"


def _number(metadata: dict, key: str, kind, model_name: str):
    try:
        value = kind(metadata[key])
    except ValueError:
        raise ModelContractError(f"{model_name}: metadata {key}={_shown(metadata[key])} is not a number") from None
    if kind is float and not math.isfinite(value):
        raise ModelContractError(f"{model_name}: metadata {key}={_shown(metadata[key])} is not a finite number")
    return value


def _numbers(metadata: dict, key: str, count: int, model_name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in metadata[key].split(","))
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ModelContractError(
            f"{model_name}: metadata {key}={_shown(metadata[key])} should be {count} comma-separated finite numbers"
        )
    return values


def read_normalisation(metadata: dict[str, str], model_name: str = "model") -> tuple[tuple, tuple]:
    """(mean, std) per RGB channel from a model's metadata, as contract_metadata() wrote them."""
    try:
        mean, std = (tuple(float(v) for v in metadata[key].split(",")) for key in (MEAN_KEY, STD_KEY))
    except (KeyError, ValueError):
        raise ModelContractError(f"{model_name}: no valid {MEAN_KEY} / {STD_KEY} metadata") from None
    if len(mean) != 3 or len(std) != 3 or min(std) <= 0:
        raise ModelContractError(f"{model_name}: {MEAN_KEY} / {STD_KEY} must be three numbers each, std > 0")
    return mean, std


# Wheel tracks ---------------------------------------------------------------------------
# A model may also estimate friction per wheel track (docs/model-contract.md#wheel-tracks):
# four more outputs per track, named after it, and metadata naming the tracks and the BEV
# columns each one pools. A model without them is a whole-ROI model, as before. Read and
# checked by siwnet.runtime.track_outputs.

TRACK_NAMES = ("left", "right")
TRACKS_KEY = "siwnet.tracks"  # "left,right"
TRACK_COLUMNS_KEY = "siwnet.track_bev_columns"  # "first,last;first,last": each track's BEV column span
TRACK_SIGMA_SCALE_KEY = "siwnet.track_sigma_scale"  # the conformal scale of the tracks' sigma
TRACK_TRAINED_ON_KEY = "siwnet.track_trained_on"


def track_output_names(track: str) -> tuple[str, ...]:
    """friction_left, sigma_left, lower_left, upper_left for track "left"."""
    return tuple(f"{name}_{track}" for name in OUTPUT_NAMES)


TRACK_OUTPUT_NAMES = tuple(name for track in TRACK_NAMES for name in track_output_names(track))


# The baked input form -------------------------------------------------------------------
# A baked model (`siwnet bake`) is a contract model whose graph begins with the camera's BEV
# warp: its one input is `frame` instead of `bev`, and its metadata carries the contract's
# keys plus the ones below, so that the model describes its own camera. The runtime reads
# them with onnxruntime (never the onnx package).

FRAME_INPUT_NAME = "frame"
PIXEL_FORMATS = ("bgr", "rgb", "nv12")

INPUT_KEY = "siwnet.input"  # "frame" for a baked model
PIXEL_FORMAT_KEY = "siwnet.pixel_format"
FRAME_SIZE_KEY = "siwnet.frame_size"  # "W,H" of the frames the graph takes (after the scale)
FRAME_SCALE_KEY = "siwnet.frame_scale"  # K: frames decoded at 1/K of the calibrated size
CALIBRATION_SHA256_KEY = "siwnet.calibration_sha256"  # of the calibration file's bytes
CALIBRATION_KEY = "siwnet.calibration"  # the calibration file's own text
WARP_KEY = "siwnet.warp"  # how the warp was baked, in words
BAKED_KEYS = (INPUT_KEY, PIXEL_FORMAT_KEY, FRAME_SIZE_KEY, FRAME_SCALE_KEY, CALIBRATION_SHA256_KEY, CALIBRATION_KEY)


def calibration_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class BakedInput:
    """What a baked model says about the frames it takes."""

    pixel_format: str
    frame_size: tuple[int, int]  # W, H of the input frames
    scale: int
    calibration_sha256: str
    calibration_text: str
    warp: str

    def frame_shape(self) -> tuple[int, ...]:
        """Shape of one input frame: (H, W, 3), or (H * 3 / 2, W) for NV12."""
        width, height = self.frame_size
        return (height * 3 // 2, width) if self.pixel_format == "nv12" else (height, width, 3)


def is_baked(session) -> bool:
    inputs = session.get_inputs()
    return len(inputs) == 1 and inputs[0].name == FRAME_INPUT_NAME


def read_baked_input(session, model_name: str = "model") -> BakedInput:
    """The BakedInput of a session whose input is `frame`, checked against its graph input."""
    metadata = session.get_modelmeta().custom_metadata_map
    absent = [key for key in BAKED_KEYS if key not in metadata]
    if absent:
        raise ModelContractError(
            f"{model_name}: input {FRAME_INPUT_NAME!r} but baked metadata missing: "
            f"{', '.join(absent)}; bake it again with `siwnet bake`"
        )
    pixel_format = metadata[PIXEL_FORMAT_KEY]
    if pixel_format not in PIXEL_FORMATS:
        raise ModelContractError(
            f"{model_name}: pixel format {_shown(pixel_format)} is not one of {', '.join(PIXEL_FORMATS)}"
        )
    try:
        width, height = (int(v) for v in metadata[FRAME_SIZE_KEY].split(","))
        scale = int(metadata[FRAME_SCALE_KEY])
    except ValueError:
        raise ModelContractError(
            f"{model_name}: metadata {FRAME_SIZE_KEY} / {FRAME_SCALE_KEY} are not integers (expected W,H and K)"
        ) from None
    text = metadata[CALIBRATION_KEY]
    if calibration_sha256(text.encode("utf-8")) != metadata[CALIBRATION_SHA256_KEY]:
        raise ModelContractError(
            f"{model_name}: the calibration stored in the model does not match its "
            f"{CALIBRATION_SHA256_KEY}; the file is damaged: bake it again"
        )
    baked = BakedInput(
        pixel_format, (width, height), scale, metadata[CALIBRATION_SHA256_KEY], text, metadata.get(WARP_KEY, "")
    )
    frame = session.get_inputs()[0]
    expected = ["N", *baked.frame_shape()]
    shape = list(frame.shape)
    if frame.type != "tensor(uint8)" or len(shape) != len(expected) or shape[1:] != expected[1:]:
        raise ModelContractError(
            f"{model_name}: input {FRAME_INPUT_NAME!r} is {frame.type} {shape}, its metadata "
            f"says uint8 {expected}; bake it again"
        )
    return baked


def read_baked_contract(session, model_name: str = "model"):
    """(ModelContract, BakedInput) of a baked model's session: the contract's outputs and keys, and its frame."""
    check_outputs(session, model_name)
    metadata = session.get_modelmeta().custom_metadata_map
    check_format(metadata, model_name)
    try:
        side = int(metadata[INPUT_SIZE_KEY])
    except ValueError:
        raise ModelContractError(
            f"{model_name}: metadata {INPUT_SIZE_KEY}={_shown(metadata[INPUT_SIZE_KEY])} is not a number"
        ) from None
    return read_metadata(metadata, side, model_name), read_baked_input(session, model_name)
