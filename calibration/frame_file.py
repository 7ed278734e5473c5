"""Reading one camera frame (PNG or JPEG) for `siwnet calibrate check` and `preview`.

A frame file is untrusted: its size in pixels is read from the header before decoding,
so a small file that claims a huge image is refused without allocating it. (The
runtime has its own, fuller decoder with reduced-size JPEG decoding; calibration does
not depend on the runtime.)
"""

from __future__ import annotations

import stat
import struct
from pathlib import Path

import cv2
import numpy as np

MAX_FILE_BYTES = 256 * 1024 * 1024
MAX_PIXELS = 40_000_000
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOF_MARKERS = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


class FrameFileError(ValueError):
    """A frame file that cannot be used; str is one line without the path."""


def frame_size_from_header(data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG or JPEG header, without decoding."""
    if data.startswith(_PNG_SIGNATURE):
        if len(data) < 24 or data[12:16] != b"IHDR":
            raise FrameFileError("PNG header is truncated")
        return struct.unpack(">II", data[16:24])
    if data.startswith(b"\xff\xd8"):
        position = 2
        while position + 4 <= len(data):
            if data[position] != 0xFF:
                raise FrameFileError("JPEG header is corrupt")
            marker = data[position + 1]
            if marker == 0xFF:  # fill byte
                position += 1
                continue
            length = struct.unpack(">H", data[position + 2 : position + 4])[0]
            if marker in _JPEG_SOF_MARKERS:
                if position + 9 > len(data):
                    break
                height, width = struct.unpack(">HH", data[position + 5 : position + 9])
                return width, height
            position += 2 + length
        raise FrameFileError("JPEG header is truncated (no frame size found)")
    raise FrameFileError("is not a PNG or JPEG image")


def read_frame(path: str | Path, max_pixels: int = MAX_PIXELS) -> np.ndarray:
    """The frame as H x W x 3 uint8 BGR (grey is expanded, alpha dropped)."""
    path = Path(path)
    try:
        status = path.stat()
        if not stat.S_ISREG(status.st_mode):
            raise FrameFileError("is not a regular file")
        if status.st_size > MAX_FILE_BYTES:
            raise FrameFileError(f"is {status.st_size} bytes, more than the {MAX_FILE_BYTES} a frame may have")
        data = path.read_bytes()
    except FileNotFoundError:
        raise FrameFileError("not found") from None
    except OSError as error:
        raise FrameFileError(f"cannot be read ({error.strerror or error})") from None
    width, height = frame_size_from_header(data)
    if width == 0 or height == 0 or width * height > max_pixels:
        raise FrameFileError(f"claims {width}x{height} pixels; a frame may have 1 to {max_pixels} pixels")
    frame = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if frame is None or frame.shape[:2] != (height, width):
        raise FrameFileError("cannot be decoded (corrupt or truncated image data)")
    return frame
