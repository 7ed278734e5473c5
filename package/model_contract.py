"""The ONNX model contract (format version 1): the one place that defines it.

The export writes `contract_metadata()` into every model; the runtime checks a session
with `read_contract()`. The model file describes itself: input size, normalisation,
interval level and grip range live in its metadata, and the runtime reads them instead
of assuming them. Any ONNX file that does not follow the contract is refused in one line.
"""

from __future__ import annotations

from dataclasses import dataclass

FORMAT_VERSION = "1"
INPUT_NAME = "bev"
INPUT_SIZE = 324  # BEV side in pixels
CHANNEL_ORDER = "BGR"  # what OpenCV decodes; the graph reorders to RGB itself
OUTPUT_NAMES = ("friction", "sigma", "lower", "upper")
# The optical road sensor's grip factor range; friction f = (grip - low) / (high - low).
GRIP_RANGE = (0.09, 0.82)
DEFAULT_INTERVAL_LEVEL = 0.9
# How the network is quantised: "none", "int8-qdq" (U8S8) or "int8-qdq-s8s8" (S8S8).
QUANTIZATION_KEY = "siwnet.quantization"
# What the runtime itself needs; the other metadata keys are informative.
REQUIRED_METADATA = (
    "siwnet.format", "siwnet.input_size", "siwnet.channel_order", "siwnet.interval_level", "siwnet.grip_range",
)


def friction_from_grip(grip, grip_range: tuple[float, float] = GRIP_RANGE):
    """Friction factor(s) in [0, 1] for the optical road sensor's grip factor(s)."""
    low, high = grip_range
    return (grip - low) / (high - low)


def grip_from_friction(friction, grip_range: tuple[float, float] = GRIP_RANGE):
    """Grip factor(s) of the optical road sensor for friction factor(s) in [0, 1]."""
    low, high = grip_range
    return low + friction * (high - low)


def contract_metadata(mean, std, interval_level: float, sigma_scale: float, quantization: str,
                      weights_sha256: str, trained_on: str) -> dict[str, str]:
    """The metadata_props of a model of this format (mean and std per RGB channel)."""
    return {
        "siwnet.format": FORMAT_VERSION,
        "siwnet.input_size": str(INPUT_SIZE),
        "siwnet.channel_order": CHANNEL_ORDER,
        "siwnet.mean": ",".join(f"{v:.8g}" for v in mean),
        "siwnet.std": ",".join(f"{v:.8g}" for v in std),
        "siwnet.interval_level": f"{interval_level:g}",
        "siwnet.sigma_scale": f"{sigma_scale:.8g}",
        "siwnet.grip_range": ",".join(f"{v:g}" for v in GRIP_RANGE),
        QUANTIZATION_KEY: quantization,
        "siwnet.weights_sha256": weights_sha256,
        "siwnet.trained_on": trained_on,
    }


class ModelContractError(ValueError):
    """An ONNX file that is not a SIWNet model of a supported format version."""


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

    def grip_from_friction(self, friction):
        """Grip factor(s) for friction factor(s), on this model's grip range."""
        return grip_from_friction(friction, self.grip_range)


def read_contract(session, model_name: str = "model") -> ModelContract:
    """Check an onnxruntime InferenceSession against the contract and return its metadata.

    model_name is used in messages (e.g. the file path).
    """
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

    metadata = session.get_modelmeta().custom_metadata_map
    if "siwnet.format" not in metadata:
        raise ModelContractError(
            f"{model_name}: no SIWNet metadata (siwnet.format missing): export it with `siwnet export`"
        )
    if metadata["siwnet.format"] != FORMAT_VERSION:
        raise ModelContractError(
            f"{model_name}: model format {metadata['siwnet.format']!r} is not supported by this runtime "
            f"(supports {FORMAT_VERSION!r}); use a matching runtime or re-export the model"
        )
    absent = [key for key in REQUIRED_METADATA if key not in metadata]
    if absent:
        raise ModelContractError(f"{model_name}: metadata incomplete, missing {', '.join(absent)}")

    input_size = _number(metadata, "siwnet.input_size", int, model_name)
    if input_size != shape[1]:
        raise ModelContractError(
            f"{model_name}: metadata says input size {input_size} but the input is {shape[1]}x{shape[2]}"
        )
    if metadata["siwnet.channel_order"] != CHANNEL_ORDER:
        raise ModelContractError(
            f"{model_name}: channel order {metadata['siwnet.channel_order']!r}; this runtime feeds {CHANNEL_ORDER}"
        )
    grip_range = _numbers(metadata, "siwnet.grip_range", 2, model_name)
    level = _number(metadata, "siwnet.interval_level", float, model_name)
    if not 0.0 < level < 1.0:
        raise ModelContractError(f"{model_name}: interval level {level} is not in (0, 1)")
    return ModelContract(
        input_size=input_size,
        channel_order=CHANNEL_ORDER,
        interval_level=level,
        sigma_scale=_number(metadata, "siwnet.sigma_scale", float, model_name) if "siwnet.sigma_scale" in metadata else 1.0,
        grip_range=(grip_range[0], grip_range[1]),
        quantization=metadata.get(QUANTIZATION_KEY, "unknown"),
        weights_sha256=metadata.get("siwnet.weights_sha256", ""),
        trained_on=metadata.get("siwnet.trained_on", ""),
    )


def _number(metadata: dict, key: str, kind, model_name: str):
    try:
        return kind(metadata[key])
    except ValueError:
        raise ModelContractError(f"{model_name}: metadata {key}={metadata[key]!r} is not a number") from None


def _numbers(metadata: dict, key: str, count: int, model_name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in metadata[key].split(","))
    except ValueError:
        values = ()
    if len(values) != count:
        raise ModelContractError(
            f"{model_name}: metadata {key}={metadata[key]!r} should be {count} comma-separated numbers"
        )
    return values


def read_normalisation(metadata: dict[str, str], model_name: str = "model") -> tuple[tuple, tuple]:
    """(mean, std) per RGB channel from a model's metadata, as contract_metadata() wrote them."""
    try:
        mean, std = (tuple(float(v) for v in metadata[key].split(",")) for key in ("siwnet.mean", "siwnet.std"))
    except (KeyError, ValueError):
        raise ModelContractError(f"{model_name}: no valid siwnet.mean / siwnet.std metadata") from None
    if len(mean) != 3 or len(std) != 3 or min(std) <= 0:
        raise ModelContractError(f"{model_name}: siwnet.mean / siwnet.std must be three numbers each, std > 0")
    return mean, std
