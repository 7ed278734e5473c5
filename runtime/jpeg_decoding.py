"""JPEG frames: a structure walk before decoding, then a strict libjpeg-turbo decode.

The walk (cheap: it skips header segments by their length and finds the end of each
scan's entropy-coded data with one regular-expression search) refuses frames that
would cost unbounded decode work (too many scans or segments) and frames that end
before their end-of-image marker. Bytes after that marker, as camera capture buffers
leave them, are ignored.

The decode goes through libjpeg-turbo's TurboJPEG API (the `simplejpeg` wheel) with
warnings turned into errors: "Corrupt JPEG data", "premature end of data segment" and
extraneous bytes make the frame an error, never a plausible but wrong picture. Its
pixels equal OpenCV's `cv2.imdecode` (the same libjpeg-turbo, the same accurate integer
DCT and fancy upsampling) at full and reduced scale. Where simplejpeg cannot be imported,
or SIWNET_JPEG_DECODER=opencv asks for it (for comparisons), cv2.imdecode decodes after
the same walk; it cannot see corruption inside the entropy-coded data (docs/inference.md,
Frame files).
"""

from __future__ import annotations

import os
import re
import struct

import cv2
import numpy as np

from siwnet.calibration.calibration import FrameError

try:
    import simplejpeg
except ImportError:  # the runtime still works through OpenCV, less strictly
    simplejpeg = None

DECODER_VARIABLE = "SIWNET_JPEG_DECODER"
LIBJPEG_TURBO, OPENCV = "libjpeg-turbo", "opencv"

# An ordinary progressive JPEG has about 10 scans, a baseline one 1 to 4. Each scan is a
# pass over the whole coefficient buffer, so the count bounds the decode work
# (a 1920x1024 frame costs about 0.2 ms per scan).
MAX_SCANS = 100
# Tables, application data and scans together; cameras write about 10 to 40.
MAX_SEGMENTS = 1000

# The next marker after entropy-coded data: 0xFF followed by anything but a stuffed zero,
# a restart marker (0xD0-0xD7) or another 0xFF (fill).
_NEXT_MARKER = re.compile(rb"\xff[^\x00\xd0-\xd7\xff]")
_STANDALONE = {0x01, *range(0xD0, 0xD8)}  # markers without a length field
_SOS, _EOI = 0xDA, 0xD9


def _choose_decoder() -> tuple[str, str | None]:
    asked = os.environ.get(DECODER_VARIABLE, "").strip().lower()
    if asked == OPENCV:
        return OPENCV, f"JPEG frames decoded by OpenCV ({DECODER_VARIABLE}=opencv): corrupt scan data is not detected"
    if simplejpeg is None:
        return OPENCV, (
            "simplejpeg is not installed: JPEG frames decoded by OpenCV, which does not detect corrupt "
            "scan data and is slower; install it (pip install simplejpeg)"
        )
    return LIBJPEG_TURBO, None


DECODER, DECODER_WARNING = _choose_decoder()


def decoder_warning() -> str | None:
    """One line for the run summary when JPEG frames are not decoded strictly, else None."""
    return DECODER_WARNING


def check_structure(data: bytes) -> int:
    """Walk the JPEG's segments to its end-of-image marker: the number of scans, or FrameError.

    Refuses a file that ends before its end-of-image marker (truncated), has bytes
    where a marker should be, or more than MAX_SCANS scans or MAX_SEGMENTS segments.
    """
    position, scans, segments, size = 2, 0, 0, len(data)
    while True:
        if position + 2 > size:
            raise FrameError("truncated JPEG (no end-of-image marker): the file was cut short")
        if data[position] != 0xFF:
            raise FrameError(f"corrupt JPEG (no marker at byte {position} where one must be)")
        marker = data[position + 1]
        if marker == 0xFF:  # fill byte before a marker
            position += 1
            continue
        if marker == _EOI:
            return scans
        if marker in _STANDALONE:
            position += 2
            continue
        segments += 1
        if segments > MAX_SEGMENTS:
            raise FrameError(f"JPEG with more than {MAX_SEGMENTS} segments: refused (decode work limit)")
        if position + 4 > size:
            raise FrameError("truncated JPEG (inside a segment header): the file was cut short")
        (length,) = struct.unpack_from(">H", data, position + 2)
        end = position + 2 + length
        if length < 2 or end > size:
            raise FrameError("truncated or corrupt JPEG (a segment runs past the end of the file)")
        if marker != _SOS:
            position = end
            continue
        scans += 1
        if scans > MAX_SCANS:
            raise FrameError(
                f"JPEG with more than {MAX_SCANS} scans: refused (decode work limit; "
                "an ordinary progressive JPEG has about 10)"
            )
        found = _NEXT_MARKER.search(data, end)
        if found is None:
            raise FrameError("truncated JPEG (scan data without an end-of-image marker): the file was cut short")
        position = found.start()


def decode(
    data: bytes, size: tuple[int, int], channels: int, reduction: int, out: np.ndarray | None = None
) -> np.ndarray:
    """8-bit pixels of a JPEG: BGR (H, W, 3), or grey (H, W) for channels 1; FrameError if unusable.

    size: (height, width) from the file's header, already read by the caller. reduction k
    decodes a colour frame at ceil(size / k) (DCT scaling), as OpenCV's IMREAD_REDUCED_COLOR_k
    does; grey frames are always decoded in full (the raw Bayer check needs every pixel). out:
    a C-contiguous uint8 array of the decoded shape to
    decode a colour frame into (ignored unless it has exactly the decoded shape). FrameError
    for corrupt data.
    """
    # The strict decoder finds truncation itself; the walk is needed for the scan limit only
    # where the bytes of a start-of-scan marker occur more often than scans may (a count is
    # 20 times cheaper than the walk). OpenCV's decode needs the walk's structure check.
    if DECODER == OPENCV or data.count(b"\xff\xda") > MAX_SCANS:
        check_structure(data)
    if channels == 4:  # CMYK / YCCK: checked strictly, converted to BGR as OpenCV does
        if DECODER == LIBJPEG_TURBO:
            _strict(data, "CMYK")
        return _opencv(data, cv2.IMREAD_COLOR, 1)
    grey = channels == 1
    if DECODER == OPENCV:
        return _opencv(data, cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR, 1 if grey else reduction)
    if grey:
        return _strict(data, "GRAY")[..., 0]
    height, width = size
    if reduction == 1:
        return _strict(data, "BGR", buffer=_fits(out, (height, width, 3)))
    wanted = (-(-height // reduction), -(-width // reduction))
    # TurboJPEG picks the smallest of its n/8 scales that reaches min_height and min_width;
    # for tiny frames that may not be 1/k, and then OpenCV's own scaling is used after the check.
    if _header(data, min_height=wanted[0], min_width=wanted[1]) != wanted:
        _strict(data, "BGR")
        return _opencv(data, cv2.IMREAD_COLOR, reduction)
    return _strict(data, "BGR", min_height=wanted[0], min_width=wanted[1], buffer=_fits(out, (*wanted, 3)))


def _header(data: bytes, **scale: int) -> tuple[int, int]:
    """(height, width) the decode gives at the scale asked for."""
    try:
        height, width = simplejpeg.decode_jpeg_header(data, strict=True, **scale)[:2]
        return (height, width)
    except ValueError as error:
        raise _corrupt(error) from None


def _strict(data: bytes, colorspace: str, **scale: int | np.ndarray | None) -> np.ndarray:
    if scale.get("buffer") is None:
        scale.pop("buffer", None)
    try:
        image: np.ndarray = simplejpeg.decode_jpeg(data, colorspace, strict=True, **scale)
        return image
    except ValueError as error:
        raise _corrupt(error) from None


def _corrupt(error: ValueError) -> FrameError:
    reason = str(error).strip().rstrip(".") or "the decoder refused it"
    if "premature end of jpeg file" in reason.lower():
        return FrameError(f"truncated JPEG ({reason}): the file was cut short")
    return FrameError(f"corrupt JPEG data ({reason}): the frame is damaged and was not used")


_REDUCED = {
    (cv2.IMREAD_COLOR, 1): cv2.IMREAD_COLOR,
    (cv2.IMREAD_COLOR, 2): cv2.IMREAD_REDUCED_COLOR_2,
    (cv2.IMREAD_COLOR, 4): cv2.IMREAD_REDUCED_COLOR_4,
    (cv2.IMREAD_COLOR, 8): cv2.IMREAD_REDUCED_COLOR_8,
    (cv2.IMREAD_GRAYSCALE, 1): cv2.IMREAD_GRAYSCALE,
}


def _opencv(data: bytes, mode: int, reduction: int) -> np.ndarray:
    # EXIF rotation would change the frame geometry the calibration was made for.
    image = cv2.imdecode(np.frombuffer(data, np.uint8), _REDUCED[mode, reduction] | cv2.IMREAD_IGNORE_ORIENTATION)
    if image is None:
        raise FrameError("corrupt JPEG data: the image could not be decoded")
    return image


def _fits(out: np.ndarray | None, shape: tuple[int, int, int]) -> np.ndarray | None:
    """out where it is a C-contiguous uint8 array of the decoded frame's shape, else None."""
    if out is None or out.shape != shape or out.dtype != np.uint8 or not out.flags.c_contiguous:
        return None
    return out
