"""Safe reading and decoding of camera frames (JPEG, PNG, TIFF, BMP, WebP, PPM/PGM) into 8-bit BGR arrays.

A frame file is untrusted input. Its header is parsed before any decoding
(image_headers.py), so that a file claiming a huge size is refused without allocating
it, and so that frames whose meaning is ambiguous (16-bit, raw Bayer) are refused with
the conversion they need instead of being decoded into something that looks normal.
JPEG frames are decoded strictly by libjpeg-turbo (jpeg_decoding.py): corrupt data is
an error, never a plausible picture. The other formats are decoded by OpenCV.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.calibration import DECODE_REDUCTIONS
from siwnet.calibration.calibration import FrameError as FrameError  # this module's readers raise it
from siwnet.runtime import jpeg_decoding
from siwnet.runtime.image_headers import ImageHeader, png_is_truncated
from siwnet.runtime.image_headers import probe_header as probe_header  # estimator: a frame's size before decoding

# Every format image_headers.py reads: JPEG, PNG, TIFF, BMP, WebP, PPM/PGM.
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".jpe", ".png", ".tif", ".tiff", ".bmp", ".webp", ".ppm", ".pgm", ".pnm")
# 1920x1024 is 2 Mpx; 40 Mpx leaves room for any vehicle camera and keeps one
# decoded frame under 120 MB.
DEFAULT_MAX_PIXELS = 40_000_000
# A compressed frame larger than this is not a camera frame.
MAX_FILE_BYTES = 256 * 1024 * 1024

# Share of the pixel-to-pixel variation explained by the 2x2 colour filter pattern
# above which a single-channel frame is taken for raw Bayer data. Natural grey
# images stay below 0.05; raw frames of real scenes, whose colour channels are
# not white balanced, lie well above 0.3.
BAYER_PATTERN_THRESHOLD = 0.25


def read_frame_bytes(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The file's bytes, or FrameError for missing, unreadable, empty or oversized files."""
    path = Path(path)
    try:
        status = path.stat()
        if stat.S_ISDIR(status.st_mode):
            raise FrameError(_folder_problem(path))
        if not stat.S_ISREG(status.st_mode):
            # A fifo or device would block or never end.
            raise FrameError("not a regular file (a pipe or device?)")
        size = status.st_size
        if size > max_bytes:
            raise FrameError(f"file is {size} bytes, more than the {max_bytes} a frame may have")
        data = path.read_bytes()
    except PermissionError:
        raise FrameError("cannot read the file: permission denied") from None
    except FileNotFoundError:
        raise FrameError("file not found") from None
    except OSError as error:
        raise FrameError(f"cannot read the file: {error.strerror or error}") from None
    if not data:
        raise FrameError("empty file (0 bytes)")
    return data


def _folder_problem(path: Path) -> str:
    """What to say about a folder given where a frame was expected."""
    try:
        with os.scandir(path):
            pass
    except OSError as error:  # an unreadable sub-folder of a --recursive run: its frames got no rows
        return f"cannot read this folder ({error.strerror or error}): the frames in it were not processed"
    return "is a directory, not an image file"


def decode_frame(
    data: bytes,
    reduction: int = 1,
    max_pixels: int = DEFAULT_MAX_PIXELS,
    header: ImageHeader | None = None,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Decode a frame file's bytes into an 8-bit BGR array of shape (H, W, 3).

    reduction 2, 4 or 8 decodes a colour JPEG at that fraction of its size (DCT scaling
    gives ceil(size / reduction), as OpenCV's IMREAD_REDUCED_COLOR does); other frames
    are always decoded in full, so check the returned shape to know which scale was used.
    out: a uint8 array of exactly the decoded colour JPEG's shape to decode into (the
    result is then out itself); ignored otherwise.
    Greyscale and BGRA/grey+alpha frames are converted to BGR; 16-bit and raw
    single-channel Bayer frames are refused with the conversion they need.
    """
    if reduction not in DECODE_REDUCTIONS:
        raise ValueError(f"reduction must be one of {DECODE_REDUCTIONS}, not {reduction}")
    header = probe_header(data) if header is None else header  # callers that probed already pass it
    check_pixel_limit(header, max_pixels)
    if header.bit_depth > 8:
        raise FrameError(_high_bit_depth_advice(header))
    if header.raw_bayer:
        raise FrameError(_BAYER_ADVICE)
    if header.format == "jpeg":
        image = jpeg_decoding.decode(data, (header.height, header.width), header.channels, reduction, out)
        return _grey_to_bgr(image) if header.channels == 1 else image

    buffer = np.frombuffer(data, dtype=np.uint8)
    if header.channels == 1:
        return _grey_to_bgr(_imdecode(buffer, cv2.IMREAD_GRAYSCALE, header, data))
    if header.format == "png" and header.channels in (2, 4):
        image = _imdecode(buffer, cv2.IMREAD_UNCHANGED, header, data)
        if image.ndim == 2:
            return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        if image.shape[2] == 4:
            return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)  # alpha carries no road information
        return image
    return _imdecode(buffer, cv2.IMREAD_COLOR, header, data)


def check_pixel_limit(header: ImageHeader, max_pixels: int = DEFAULT_MAX_PIXELS) -> None:
    """FrameError when the header claims more pixels than a frame may have."""
    pixels = header.width * header.height
    if pixels > max_pixels:
        raise FrameError(
            f"header claims {header.width}x{header.height} = {pixels} pixels, over the limit of "
            f"{max_pixels}; refused before decoding (raise the pixel limit if the camera really is that large)"
        )


def looks_like_bayer(grey: np.ndarray) -> bool:
    """Whether a single-channel 8-bit frame carries a 2x2 colour-filter mosaic.

    In a mosaic, neighbouring pixels sit behind different colour filters, so their
    difference has a consistent sign over the whole frame (red is darker than green
    nearly everywhere in raw data); in a natural grey image it averages out.
    """
    height, width = grey.shape[0] // 2 * 2, grey.shape[1] // 2 * 2
    if height < 2 or width < 2:
        return False
    pixels = grey[:height, :width].astype(np.float32)
    phases = [pixels[0::2, 0::2], pixels[0::2, 1::2], pixels[1::2, 0::2], pixels[1::2, 1::2]]
    score = 0.0
    for i in range(4):
        for j in range(i + 1, 4):
            difference = phases[i] - phases[j]
            spread = float(np.mean(np.abs(difference)))
            if spread > 1.0:  # flat frames carry no evidence either way
                score = max(score, abs(float(np.mean(difference))) / spread)
    return score > BAYER_PATTERN_THRESHOLD


_BAYER_ADVICE = (
    "single-channel frame with a 2x2 colour-filter pattern: raw Bayer data; demosaic it "
    "to BGR first (e.g. cv2.cvtColor(raw, cv2.COLOR_BayerRG2BGR) with your sensor's pattern)"
)


def _grey_to_bgr(grey: np.ndarray) -> np.ndarray:
    # Full resolution: the Bayer check needs every pixel of the mosaic.
    if looks_like_bayer(grey):
        raise FrameError(_BAYER_ADVICE)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


def _imdecode(buffer: np.ndarray, mode: int, header: ImageHeader, data: bytes) -> np.ndarray:
    # EXIF rotation would change the frame geometry the calibration was made for.
    image = cv2.imdecode(buffer, mode | cv2.IMREAD_IGNORE_ORIENTATION)
    if image is None:
        if header.format == "png" and png_is_truncated(data):
            raise FrameError("truncated PNG (its chunks run past the end of the file): the file was cut short")
        raise FrameError(f"corrupt {header.format.upper()} data: the image could not be decoded")
    return image


def _high_bit_depth_advice(header: ImageHeader) -> str:
    # Sensors deliver 10, 12 or 14 bits, often stored in 16-bit files: shifting by 8 would
    # leave 12-bit data nearly black, so the shift is the data's own bit depth minus 8.
    shift = (
        "shift by the data's bit depth minus 8, e.g. (raw >> 4).astype(numpy.uint8) for 12-bit data, "
        ">> 8 for data that uses all 16 bits"
    )
    if header.channels == 1:
        return (
            f"{header.bit_depth}-bit single-channel {header.format.upper()} frame (raw sensor data?): "
            f"demosaic it to BGR (cv2.cvtColor with COLOR_Bayer*2BGR) and convert to 8 bits per channel "
            f"first: {shift}"
        )
    return f"{header.bit_depth}-bit {header.format.upper()} frame: convert it to 8 bits per channel first: {shift}"
