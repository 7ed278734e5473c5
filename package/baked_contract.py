"""The baked input form of the model contract: camera frame in, the contract's outputs out.

A baked model (`siwnet bake`) is a contract model whose graph begins with the camera's
BEV warp; its one input is `frame` instead of `bev`, and its metadata carries the
contract's keys plus the ones below, so that the model describes its own camera. The
runtime reads them with onnxruntime (never the onnx package).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

from siwnet.model_contract import ModelContractError, _shown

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
        raise ModelContractError(f"{model_name}: input {FRAME_INPUT_NAME!r} but baked metadata missing: "
                                 f"{', '.join(absent)}; bake it again with `siwnet bake`")
    pixel_format = metadata[PIXEL_FORMAT_KEY]
    if pixel_format not in PIXEL_FORMATS:
        raise ModelContractError(f"{model_name}: pixel format {_shown(pixel_format)} is not one of "
                                 f"{', '.join(PIXEL_FORMATS)}")
    try:
        width, height = (int(v) for v in metadata[FRAME_SIZE_KEY].split(","))
        scale = int(metadata[FRAME_SCALE_KEY])
    except ValueError:
        raise ModelContractError(f"{model_name}: metadata {FRAME_SIZE_KEY} / {FRAME_SCALE_KEY} are not integers "
                                 "(expected W,H and K)") from None
    text = metadata[CALIBRATION_KEY]
    if calibration_sha256(text.encode("utf-8")) != metadata[CALIBRATION_SHA256_KEY]:
        raise ModelContractError(f"{model_name}: the calibration stored in the model does not match its "
                                 f"{CALIBRATION_SHA256_KEY}; the file is damaged: bake it again")
    baked = BakedInput(pixel_format, (width, height), scale, metadata[CALIBRATION_SHA256_KEY], text,
                       metadata.get(WARP_KEY, ""))
    frame = session.get_inputs()[0]
    expected = ["N", *baked.frame_shape()]
    shape = list(frame.shape)
    if frame.type != "tensor(uint8)" or len(shape) != len(expected) or shape[1:] != expected[1:]:
        raise ModelContractError(f"{model_name}: input {FRAME_INPUT_NAME!r} is {frame.type} {shape}, its metadata "
                                 f"says uint8 {expected}; bake it again")
    return baked


def read_baked_contract(session, model_name: str = "model"):
    """(ModelContract, BakedInput) of a baked model's session: the contract's outputs and keys, and its frame."""
    from siwnet.model_contract import INPUT_SIZE_KEY, check_format, check_outputs, read_metadata

    check_outputs(session, model_name)
    metadata = session.get_modelmeta().custom_metadata_map
    check_format(metadata, model_name)
    try:
        side = int(metadata[INPUT_SIZE_KEY])
    except ValueError:
        raise ModelContractError(f"{model_name}: metadata {INPUT_SIZE_KEY}={_shown(metadata[INPUT_SIZE_KEY])} "
                                 "is not a number") from None
    return read_metadata(metadata, side, model_name), read_baked_input(session, model_name)
