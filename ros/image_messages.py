"""Camera frames from ROS image messages: sensor_msgs CompressedImage and Image.

A CompressedImage carries a JPEG or PNG file's bytes: they go to the runtime's strict
decoder like a frame file, so damaged data is an error, never a concealed picture. An Image
carries raw pixels: 8-bit colour and grey encodings become a BGR array here, with the same
checks a decoded file gets (the pixel limit, the Bayer mosaic test on grey data); Bayer and
16-bit encodings are refused with the conversion they need, as raw TIFFs are.
"""

from __future__ import annotations

import cv2
import numpy as np

from siwnet.calibration.calibration import FrameError
from siwnet.runtime import frames

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
RAW_IMAGE = "sensor_msgs/msg/Image"
IMAGE_TYPES = (COMPRESSED_IMAGE, RAW_IMAGE)

# encoding -> (channels, the OpenCV conversion to BGR, or None when it is BGR already)
EIGHT_BIT = {
    "bgr8": (3, None),
    "rgb8": (3, cv2.COLOR_RGB2BGR),
    "mono8": (1, cv2.COLOR_GRAY2BGR),
    "8uc1": (1, cv2.COLOR_GRAY2BGR),
    "bgra8": (4, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, cv2.COLOR_RGBA2BGR),
    "8uc3": (3, None),
}
SIXTEEN_BIT = ("mono16", "16uc1", "16uc3", "16uc4", "bgr16", "rgb16", "bgra16", "rgba16")


def stamp_ns(message) -> int:
    """The header stamp of a message in nanoseconds (ROS 1 and ROS 2 headers alike)."""
    stamp = message.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def frame_id(message) -> str:
    return str(message.header.frame_id)


def frame_data(
    message, msgtype: str, max_pixels: int = frames.DEFAULT_MAX_PIXELS, expected_size: tuple[int, int] | None = None
) -> bytes | np.ndarray:
    """The frame a message carries: file bytes (CompressedImage) or a BGR array (Image); FrameError otherwise.

    expected_size: (width, height) of the calibrated camera; a raw frame of another size is
    refused here, as the decoder refuses a compressed one from its header.
    """
    if msgtype == COMPRESSED_IMAGE:
        data = bytes(message.data)
        if not data:
            raise FrameError("empty CompressedImage (0 bytes of data)")
        if len(data) > frames.MAX_FILE_BYTES:
            raise FrameError(
                f"CompressedImage of {len(data)} bytes, more than the {frames.MAX_FILE_BYTES} a frame may have"
            )
        return data
    if msgtype == RAW_IMAGE:
        return raw_frame(message, max_pixels, expected_size)
    raise FrameError(f"a {msgtype} message is not an image (expected {' or '.join(IMAGE_TYPES)})")


def raw_frame(
    message, max_pixels: int = frames.DEFAULT_MAX_PIXELS, expected_size: tuple[int, int] | None = None
) -> np.ndarray:
    """A sensor_msgs/Image as an 8-bit BGR array (a copy: the message buffer is not kept)."""
    width, height, step = int(message.width), int(message.height), int(message.step)
    encoding = str(message.encoding).strip().lower()
    if width <= 0 or height <= 0:
        raise FrameError(f"Image of {width}x{height} pixels: no frame")
    if width * height > max_pixels:
        raise FrameError(
            f"Image of {width}x{height} = {width * height} pixels, over the limit of {max_pixels}; "
            "refused before conversion (raise the pixel limit if the camera really is that large)"
        )
    if encoding.startswith("bayer_"):
        raise FrameError(
            f"Image with encoding {encoding}: raw Bayer data; demosaic it to bgr8 first "
            "(e.g. the image_proc debayer node, or cv2.cvtColor with COLOR_Bayer*2BGR)"
        )
    if encoding in SIXTEEN_BIT:
        raise FrameError(
            f"Image with encoding {encoding}: 16 bits per channel; convert it to 8 bits first "
            "(shift by the data's bit depth minus 8, e.g. >> 4 for 12-bit data)"
        )
    if encoding not in EIGHT_BIT:
        raise FrameError(
            f"Image with encoding {encoding or '(none)'}: not supported; "
            f"publish one of {', '.join(e for e in EIGHT_BIT if not e[0].isdigit())}"
        )
    if expected_size is not None and (width, height) != expected_size:
        raise FrameError(
            f"frame is {width}x{height} but the calibration is for {expected_size[0]}x{expected_size[1]}: "
            "use this camera's calibration file (frames are never resized)"
        )
    channels, conversion = EIGHT_BIT[encoding]
    raw = message.data
    data = (
        np.frombuffer(raw, np.uint8)
        if isinstance(raw, (bytes, bytearray, memoryview))
        else np.asarray(raw, dtype=np.uint8).reshape(-1)
    )
    row = width * channels
    if step < row:
        raise FrameError(
            f"Image step {step} is shorter than a row of {width} {encoding} pixels ({row} bytes): "
            "the message is inconsistent"
        )
    if data.size < step * (height - 1) + row:
        raise FrameError(
            f"Image data is {data.size} bytes but {width}x{height} {encoding} with step {step} needs "
            f"{step * (height - 1) + row}: the message is cut short or inconsistent"
        )
    pixels = np.lib.stride_tricks.as_strided(data, shape=(height, width, channels), strides=(step, channels, 1))
    if channels == 1:
        grey = np.ascontiguousarray(pixels[:, :, 0])
        if frames.looks_like_bayer(grey):
            raise FrameError(
                f"Image with encoding {encoding} carries a 2x2 colour-filter pattern: raw Bayer "
                "data; demosaic it to bgr8 first"
            )
        return cv2.cvtColor(grey, conversion)
    if conversion is None:
        return np.ascontiguousarray(pixels)
    return cv2.cvtColor(np.ascontiguousarray(pixels), conversion)
