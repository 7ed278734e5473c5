"""Image headers read without decoding: format, size, channels and bit depth of a frame file.

Every format a frame may come in (JPEG, PNG, TIFF, BMP, WebP, PPM/PGM) has its header
parsed here, so that a file claiming a huge size is refused before anything is
allocated, and a frame whose meaning is ambiguous (16-bit, raw Bayer) is refused with the
conversion it needs. The parsers read only the fixed fields they need and check that
each lies inside the file.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from siwnet.calibration.calibration import FrameError


@dataclass(frozen=True)
class ImageHeader:
    format: str  # "jpeg", "png", "tiff", "bmp", "webp" or "pnm"
    width: int
    height: int
    channels: int  # after decoding, before conversion to BGR
    bit_depth: int  # per channel
    raw_bayer: bool = False  # the header itself says colour-filter-array data (TIFF CFA)


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# SOF markers: baseline, extended, progressive, lossless, hierarchical, arithmetic.
_JPEG_SOF_MARKERS = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour type -> channels after decoding
_TIFF_CFA = 32803  # PhotometricInterpretation of raw colour-filter-array data
_TIFF_FLOAT = 3  # SampleFormat IEEE floating point


def probe_header(data: bytes) -> ImageHeader:
    """The frame's header, or FrameError for a file that is not a supported image."""
    if data.startswith(b"\xff\xd8"):
        return _probe_jpeg(data)
    if data.startswith(_PNG_SIGNATURE):
        return _probe_png(data)
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return _probe_tiff(data)
    if data[:4] in (b"II+\x00", b"MM\x00+"):
        raise FrameError("BigTIFF file: not supported; save the frame as a classic TIFF, PNG or JPEG")
    if data.startswith(b"BM"):
        return _probe_bmp(data)
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return _probe_webp(data)
    if data[:1] == b"P" and data[1:2] in b"123456":
        return _probe_pnm(data)
    raise FrameError(
        f"not an image of a supported format (JPEG, PNG, TIFF, BMP, WebP, PPM/PGM); the file starts with {data[:8]!r}"
    )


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
        (length,) = struct.unpack(">H", data[position + 2 : position + 4])
        if marker in _JPEG_SOF_MARKERS:
            if position + 10 > len(data):
                break
            precision, height, width, channels = struct.unpack(">BHHB", data[position + 4 : position + 10])
            if width == 0 or height == 0 or channels not in (1, 3, 4):
                raise FrameError("corrupt JPEG frame header (zero size or unusual channel count)")
            return ImageHeader("jpeg", width, height, channels, precision)
        position += 2 + length
    raise FrameError("truncated or corrupt JPEG (no frame header)")


def _probe_png(data: bytes) -> ImageHeader:
    # The IHDR chunk must come first: length 13, type, width, height, depth, colour type.
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise FrameError("truncated or corrupt PNG (no IHDR header)")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", data[16:26])
    if width == 0 or height == 0 or colour_type not in _PNG_CHANNELS:
        raise FrameError("corrupt PNG header (zero size or unknown colour type)")
    return ImageHeader("png", width, height, _PNG_CHANNELS[colour_type], bit_depth)


def png_is_truncated(data: bytes) -> bool:
    """Whether the PNG's chunks run past the end of the file before IEND (said when decoding failed)."""
    position = 8
    while position + 8 <= len(data):
        length, kind = struct.unpack_from(">I4s", data, position)
        if kind == b"IEND":
            return False
        position += 12 + length
    return True


def _probe_tiff(data: bytes) -> ImageHeader:
    order = "<" if data[:2] == b"II" else ">"
    if len(data) < 8:
        raise FrameError("truncated TIFF (no image directory)")
    (directory,) = struct.unpack_from(order + "I", data, 4)
    if directory + 2 > len(data):
        raise FrameError("truncated or corrupt TIFF (the image directory lies past the end of the file)")
    (count,) = struct.unpack_from(order + "H", data, directory)
    if directory + 2 + 12 * count > len(data):
        raise FrameError("truncated or corrupt TIFF (the image directory runs past the end of the file)")
    tags = {}
    for index in range(count):
        tag, kind, number, value = struct.unpack_from(order + "HHI4s", data, directory + 2 + 12 * index)
        tags[tag] = (kind, number, value)

    def first(tag: int, default: int) -> int:
        """The first value of a SHORT or LONG tag (inline or at its offset)."""
        if tag not in tags:
            return default
        kind, number, value = tags[tag]
        size = {3: 2, 4: 4}.get(kind)
        if size is None or number == 0:
            raise FrameError(f"corrupt TIFF (tag {tag} has an unexpected type)")
        if size * number > 4:
            (offset,) = struct.unpack(order + "I", value)
            if offset + size > len(data):
                raise FrameError("truncated or corrupt TIFF (a tag's value lies past the end of the file)")
            value = data[offset : offset + size]
        return int(struct.unpack(order + ("H" if size == 2 else "I"), value[:size])[0])

    width, height = first(256, 0), first(257, 0)
    samples, bits, photometric = first(277, 1), first(258, 1), first(262, 1)
    if not width or not height or not samples:
        raise FrameError("corrupt TIFF header (zero size or no samples)")
    if first(339, 1) == _TIFF_FLOAT:
        raise FrameError(f"floating-point TIFF ({bits}-bit samples): convert the frame to 8 bits per channel first")
    # grey (+ alpha) and RGB(A) keep their samples; palette and YCbCr decode to colour, CMYK to 4
    channels = samples if photometric in (0, 1, 2) else {3: 3, 5: 4, 6: 3, _TIFF_CFA: 1}.get(photometric, samples)
    return ImageHeader("tiff", width, height, channels, bits, raw_bayer=photometric == _TIFF_CFA)


def _probe_bmp(data: bytes) -> ImageHeader:
    if len(data) < 30:
        raise FrameError("truncated BMP (no bitmap header)")
    (pixel_offset,) = struct.unpack_from("<I", data, 10)
    (header_size,) = struct.unpack_from("<I", data, 14)
    compression = 0
    if header_size == 12:
        width, height, _planes, bits = struct.unpack_from("<HHHH", data, 18)
    elif header_size >= 40 and len(data) >= 34:
        width, height, _planes, bits, compression = struct.unpack_from("<iiHHI", data, 18)
    else:
        raise FrameError("corrupt BMP header (unknown bitmap header size)")
    height = abs(height)  # negative: rows stored top-down
    if width <= 0 or height == 0 or bits not in (1, 4, 8, 16, 24, 32):
        raise FrameError("corrupt BMP header (zero size or unknown bits per pixel)")
    if compression in (0, 3):  # uncompressed rows (BI_RGB, BI_BITFIELDS): the file must hold them all
        row = (width * bits + 31) // 32 * 4
        if pixel_offset + row * height > len(data):
            raise FrameError("truncated BMP (fewer pixel rows than the header says): the file was cut short")
    return ImageHeader("bmp", width, height, 3, 8)


def _probe_webp(data: bytes) -> ImageHeader:
    if len(data) < 30:
        raise FrameError("truncated WebP (no image header)")
    (riff_size,) = struct.unpack_from("<I", data, 4)
    if riff_size + 8 > len(data):
        raise FrameError("truncated WebP (shorter than its RIFF size): the file was cut short")
    chunk = data[12:16]
    if chunk == b"VP8 ":  # lossy: a key frame's start code, then 14-bit width and height
        if data[23:26] != b"\x9d\x01\x2a":
            raise FrameError("corrupt WebP (no key frame start code)")
        width, height = (v & 0x3FFF for v in struct.unpack_from("<HH", data, 26))
        channels = 3
    elif chunk == b"VP8L":  # lossless: signature 0x2f, then width-1, height-1, alpha hint
        if data[20] != 0x2F:
            raise FrameError("corrupt WebP (bad lossless signature)")
        (bits,) = struct.unpack_from("<I", data, 21)
        width, height = (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
        channels = 4 if bits >> 28 & 1 else 3
    elif chunk == b"VP8X":  # extended: flags, then 24-bit canvas width-1 and height-1
        width = int.from_bytes(data[24:27], "little") + 1
        height = int.from_bytes(data[27:30], "little") + 1
        channels = 4 if data[20] & 0x10 else 3
    else:
        raise FrameError("corrupt WebP (unknown image chunk)")
    if width == 0 or height == 0:
        raise FrameError("corrupt WebP header (zero size)")
    return ImageHeader("webp", width, height, channels, 8)


def _probe_pnm(data: bytes) -> ImageHeader:
    kind = data[1:2]
    if kind in b"14":
        raise FrameError("1-bit PBM image (black and white): not a camera frame")
    values: list[int] = []
    position = 2
    while len(values) < 3:
        while position < len(data) and data[position : position + 1] in b" \t\r\n\v\f":
            position += 1
        if data[position : position + 1] == b"#":  # comment to the end of the line
            end = data.find(b"\n", position)
            position = len(data) if end < 0 else end
            continue
        start = position
        while position < len(data) and data[position : position + 1].isdigit() and position - start < 10:
            position += 1
        if position == start:
            raise FrameError("truncated or corrupt PPM/PGM header")
        values.append(int(data[start:position]))
    width, height, maxval = values
    if width == 0 or height == 0 or not 0 < maxval < 65536:
        raise FrameError("corrupt PPM/PGM header (zero size or bad maximum value)")
    channels = 1 if kind in b"25" else 3
    if kind in b"56":  # binary: one whitespace byte, then every sample
        sample_bytes = 1 if maxval < 256 else 2
        if position + 1 + width * height * channels * sample_bytes > len(data):
            raise FrameError("truncated PPM/PGM (fewer pixels than the header says): the file was cut short")
    return ImageHeader("pnm", width, height, channels, maxval.bit_length())
