"""Safe reading and decoding of camera frames (JPEG, PNG) into 8-bit BGR arrays.

A frame file is untrusted input. Its header is parsed here, before any decoding, so
that a file claiming a huge size is refused without allocating it, and so that
frames whose meaning is ambiguous (16-bit, raw Bayer) are refused with the
conversion they need instead of being decoded into something that looks normal.
"""

from __future__ import annotations

import stat
import struct
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.calibration import DECODE_REDUCTIONS

# 1920x1024 is 2 Mpx; 40 Mpx leaves room for any vehicle camera and keeps one
# decoded frame under 120 MB.
DEFAULT_MAX_PIXELS = 40_000_000
# A compressed frame larger than this is not a camera frame.
MAX_FILE_BYTES = 256 * 1024 * 1024

# A JPEG decoded at 1/reduction of its size (DCT scaling) costs a fraction of a full decode.
_REDUCED_COLOR_FLAGS = dict(zip(DECODE_REDUCTIONS, (cv2.IMREAD_COLOR, cv2.IMREAD_REDUCED_COLOR_2,
                                                    cv2.IMREAD_REDUCED_COLOR_4, cv2.IMREAD_REDUCED_COLOR_8)))

# EXIF rotation would change the frame geometry the calibration was made for.
_NO_ROTATION = cv2.IMREAD_IGNORE_ORIENTATION

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# SOF markers: baseline, extended, progressive, lossless, hierarchical, arithmetic.
_JPEG_SOF_MARKERS = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour type -> channels after decoding

# Share of the pixel-to-pixel variation explained by the 2x2 colour filter pattern
# above which a single-channel frame is taken for raw Bayer data. Natural grey
# images stay below 0.05; raw frames of real scenes, whose colour channels are
# not white balanced, lie well above 0.3.
BAYER_PATTERN_THRESHOLD = 0.25


class FrameError(ValueError):
    """A frame file that cannot be used; the message says what to do about it."""


@dataclass(frozen=True)
class ImageHeader:
    format: str  # "jpeg" or "png"
    width: int
    height: int
    channels: int
    bit_depth: int


def read_frame_bytes(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The file's bytes, or FrameError for missing, unreadable, empty or oversized files."""
    path = Path(path)
    try:
        status = path.stat()
        if stat.S_ISDIR(status.st_mode):
            raise FrameError("is a directory, not an image file")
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


def probe_header(data: bytes) -> ImageHeader:
    """Size, channels and bit depth from the JPEG or PNG header, without decoding."""
    if data.startswith(_PNG_SIGNATURE):
        return _probe_png(data)
    if data.startswith(b"\xff\xd8"):
        return _probe_jpeg(data)
    return _raise_not_an_image(data)


def decode_frame(data: bytes, reduction: int = 1, max_pixels: int = DEFAULT_MAX_PIXELS,
                 header: ImageHeader | None = None) -> np.ndarray:
    """Decode a JPEG or PNG frame into an 8-bit BGR array of shape (H, W, 3).

    reduction 2, 4 or 8 decodes a colour JPEG at that fraction of its size (OpenCV's
    DCT scaling gives ceil(size / reduction)); other frames are always decoded in full,
    so check the returned shape to know which scale was used.
    Greyscale and BGRA/grey+alpha frames are converted to BGR; 16-bit and raw
    single-channel Bayer frames are refused with the conversion they need.
    """
    if reduction not in DECODE_REDUCTIONS:
        raise ValueError(f"reduction must be one of {DECODE_REDUCTIONS}, not {reduction}")
    header = probe_header(data) if header is None else header  # callers that probed already pass it
    check_pixel_limit(header, max_pixels)
    if header.bit_depth > 8:
        raise FrameError(_high_bit_depth_advice(header))
    _check_complete(data, header)

    buffer = np.frombuffer(data, dtype=np.uint8)
    if header.channels == 1:
        # Full resolution: the Bayer check needs every pixel of the mosaic.
        grey = cv2.imdecode(buffer, cv2.IMREAD_GRAYSCALE | _NO_ROTATION)
        _check_decoded(grey, header)
        if looks_like_bayer(grey):
            raise FrameError(
                "single-channel frame with a 2x2 colour-filter pattern: raw Bayer data; demosaic it "
                "to BGR first (e.g. cv2.cvtColor(raw, cv2.COLOR_BayerRG2BGR) with your sensor's pattern)"
            )
        return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    if header.channels in (2, 4):
        image = cv2.imdecode(buffer, cv2.IMREAD_UNCHANGED | _NO_ROTATION)
        _check_decoded(image, header)
        if image.ndim == 2:
            return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        if image.shape[2] == 4:
            return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)  # alpha carries no road information
        return image
    flag = _REDUCED_COLOR_FLAGS[reduction] if header.format == "jpeg" else cv2.IMREAD_COLOR
    image = cv2.imdecode(buffer, flag | _NO_ROTATION)
    _check_decoded(image, header)
    return image


def check_pixel_limit(header: ImageHeader, max_pixels: int = DEFAULT_MAX_PIXELS) -> None:
    """FrameError when the header claims more pixels than a frame may have."""
    pixels = header.width * header.height
    if pixels > max_pixels:
        raise FrameError(
            f"header claims {header.width}x{header.height} = {pixels} pixels, over the limit of "
            f"{max_pixels}; refused before decoding (raise --max-pixels if the camera really is that large)"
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


def _probe_png(data: bytes) -> ImageHeader:
    # The IHDR chunk must come first: length 13, type, width, height, depth, colour type.
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise FrameError("truncated or corrupt PNG (no IHDR header)")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", data[16:26])
    if width == 0 or height == 0 or colour_type not in _PNG_CHANNELS:
        raise FrameError("corrupt PNG header (zero size or unknown colour type)")
    return ImageHeader("png", width, height, _PNG_CHANNELS[colour_type], bit_depth)


def _probe_jpeg(data: bytes) -> ImageHeader:
    position = 2
    while position + 4 <= len(data):
        if data[position] != 0xFF:
            raise FrameError("corrupt JPEG (bad marker in the header)")
        marker = data[position + 1]
        if marker == 0xFF:  # fill byte
            position += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # markers without a length
            position += 2
            continue
        if marker in (0xD9, 0xDA):
            raise FrameError("corrupt JPEG (image data before the frame header)")
        (length,) = struct.unpack(">H", data[position + 2:position + 4])
        if marker in _JPEG_SOF_MARKERS:
            if position + 10 > len(data):
                break
            precision, height, width, channels = struct.unpack(">BHHB", data[position + 4:position + 10])
            if width == 0 or height == 0 or channels not in (1, 3, 4):
                raise FrameError("corrupt JPEG frame header (zero size or unusual channel count)")
            return ImageHeader("jpeg", width, height, channels, precision)
        position += 2 + length
    raise FrameError("truncated or corrupt JPEG (no frame header)")


def _check_complete(data: bytes, header: ImageHeader) -> None:
    # Depending on the build, OpenCV decodes a truncated JPEG into a frame whose lower
    # part is grey and only warns; such a frame gives a plausible but wrong friction.
    if header.format == "jpeg" and b"\xff\xd9" not in data[-64:]:
        raise FrameError("truncated JPEG (no end-of-image marker): the file was cut short")
    if header.format == "png" and b"IEND" not in data[-32:]:
        raise FrameError("truncated PNG (no IEND chunk): the file was cut short")


def _check_decoded(image: np.ndarray | None, header: ImageHeader) -> None:
    if image is None:
        raise FrameError(f"corrupt {header.format.upper()} data: the image could not be decoded")


def _high_bit_depth_advice(header: ImageHeader) -> str:
    if header.channels == 1:
        return (f"{header.bit_depth}-bit single-channel frame (raw sensor data?): demosaic it to BGR "
                "(cv2.cvtColor with COLOR_Bayer*2BGR) and convert to 8 bits per channel "
                "(e.g. (raw >> 8).astype(uint8) for 16-bit) first")
    return (f"{header.bit_depth}-bit {header.format.upper()} frame: convert it to 8 bits per channel "
            "(e.g. (image >> 8).astype(uint8) for 16-bit) first")


def _raise_not_an_image(data: bytes) -> ImageHeader:
    start = data[:8]
    if start.startswith(b"II*\x00") or start.startswith(b"MM\x00*") or start.startswith(b"BM"):
        raise FrameError("unsupported image format (TIFF/BMP): convert the frame to JPEG or PNG")
    raise FrameError(f"not a JPEG or PNG image (the file starts with {start!r})")
