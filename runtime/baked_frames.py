"""Frames for a baked model (`siwnet bake`): checked against the model's frame and calibration.

A baked model takes the camera frame itself, so the runtime's part is to make sure a frame
is the one the model was baked for (size, pixel format) before onnxruntime sees it, and that
a calibration given beside the model is the model's own.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.calibration import Calibration, CalibrationError, FrameError
from siwnet.calibration.warp import BevWarp
from siwnet.model_contract import BakedInput, calibration_sha256

# A calibration larger than this is not the one a model was baked with.
MAX_CALIBRATION_BYTES = 1 << 20


def check_same_calibration(
    baked: BakedInput, given: Calibration | str | Path | None, own: Calibration, model_name: str
) -> None:
    """CalibrationError unless `given` (None, a file or a Calibration) is the baked model's calibration."""
    if given is None:
        return
    if isinstance(given, Calibration):
        same = (
            given.image_size == own.image_size
            and tuple(given.bev_size) == tuple(own.bev_size)
            and np.allclose(given.bev_from_image, own.bev_from_image, rtol=1e-12, atol=0)
            and given.has_distortion == own.has_distortion
            and (
                own.distortion_coefficients is None
                or given.distortion_coefficients is None
                or not own.has_distortion
                or np.array_equal(given.distortion_coefficients, own.distortion_coefficients)
            )
        )
        if not same:
            raise CalibrationError(
                f"{model_name} is baked for another calibration than the one given; "
                "give no calibration (the model has its own) or bake the model for this camera"
            )
        return
    path = Path(given)
    try:
        data = path.read_bytes() if path.stat().st_size <= MAX_CALIBRATION_BYTES else b""
    except OSError as error:
        raise CalibrationError(f"{path}: cannot read the calibration file ({error.strerror or error})") from None
    check_same_calibration_bytes(baked, data, str(path), model_name)


def check_same_calibration_bytes(baked: BakedInput, data: bytes, name: str, model_name: str) -> None:
    """CalibrationError unless `data` (a calibration file's bytes, as read once) is the baked model's calibration."""
    if calibration_sha256(data) != baked.calibration_sha256:
        raise CalibrationError(
            f"{name} is not the calibration {model_name} was baked with (SHA-256 differs); "
            "give no calibration (the model has its own) or bake the model with this file"
        )


def model_frame(frame: np.ndarray, baked: BakedInput, model_name: str) -> np.ndarray:
    """A decoded BGR frame [H, W, 3] as the model's input, converted to its pixel format, in an
    array of its own; FrameError if it does not fit.

    Every source delivers BGR, so a 3-channel frame is always taken for BGR and converted: an
    RGB frame has BGR's shape, and handing it over as it is would feed BGR to an RGB model.
    For an NV12 model, a 2-D frame of NV12's shape [H * 3 / 2, W] (a shape no decoded frame
    of the camera has) is taken as NV12 already.
    """
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
        raise FrameError(f"frame is a {getattr(frame, 'dtype', type(frame).__name__)} array; expected uint8 pixels")
    width, height = baked.frame_size
    # New arrays: the caller may decode the next frame into the same buffer before this one
    # runs (the folder pipeline does), and the result here plays the part of a BEV, which is new.
    if frame.shape == (height, width, 3):
        if baked.pixel_format == "rgb":
            rgb: np.ndarray = np.ascontiguousarray(frame[..., ::-1])
            return rgb
        if baked.pixel_format == "nv12":
            return bgr_to_nv12(frame)
        bgr: np.ndarray = frame.copy()
        return bgr
    if baked.pixel_format == "nv12" and frame.shape == (height * 3 // 2, width):
        nv12: np.ndarray = frame.copy()
        return nv12
    raise FrameError(describe_mismatch(frame.shape, baked, model_name))


def bev_to_show(frame: np.ndarray, baked: BakedInput, warp: BevWarp) -> np.ndarray:
    """The BEV (BGR) a baked model computes inside its graph from a decoded BGR frame, for a
    picture: the frame warped with the model's own calibration, through NV12 first for an
    NV12 model (its chroma at half resolution is part of what it sees)."""
    if baked.pixel_format == "nv12" and frame.ndim == 3:
        frame = cv2.cvtColor(bgr_to_nv12(frame), cv2.COLOR_YUV2BGR_NV12)
    elif frame.ndim == 2:  # an NV12 frame given as such
        frame = cv2.cvtColor(frame, cv2.COLOR_YUV2BGR_NV12)
    return warp.warp(frame)


def check_batch(frames: np.ndarray, baked: BakedInput, model_name: str) -> np.ndarray:
    """[N, ...] frames of the model's input shape (a single frame gets N = 1); FrameError otherwise."""
    expected = baked.frame_shape()
    if frames.shape == expected:
        return frames[None]
    if frames.shape[1:] != expected:
        raise FrameError(describe_mismatch(frames.shape[1:], baked, model_name))
    return frames


def describe_mismatch(shape: tuple[int, ...], baked: BakedInput, model_name: str) -> str:
    width, height = baked.frame_size
    scale = f" (the calibrated size at 1/{baked.scale})" if baked.scale > 1 else ""
    layout = f"{baked.pixel_format.upper()} [{', '.join(map(str, baked.frame_shape()))}]"
    return (
        f"frame of shape {list(shape)} does not fit {model_name}, which is baked for {width}x{height} frames"
        f"{scale}, {layout}: use this camera's frames or bake the model for this camera"
    )


def bgr_to_nv12(frame: np.ndarray) -> np.ndarray:
    """NV12 (Y plane, then interleaved U, V at half resolution) of a BGR frame of even size."""
    height, width = frame.shape[:2]
    i420 = cv2.cvtColor(frame, cv2.COLOR_BGR2YUV_I420)  # Y, then the U plane, then the V plane
    nv12 = np.empty((height * 3 // 2, width), np.uint8)
    nv12[:height] = i420[:height]
    chroma = i420[height:].reshape(-1)
    quarter = (height // 2) * (width // 2)
    nv12[height:].reshape(-1)[0::2] = chroma[:quarter]
    nv12[height:].reshape(-1)[1::2] = chroma[quarter:]
    return nv12
