"""Safe frame decoding: header checks before decoding, refusals with the conversion needed."""

from __future__ import annotations

import os
import struct
import zlib

import cv2
import numpy as np
import pytest

from siwnet.runtime import frames
from siwnet.runtime.frames import (
    FrameError,
    decode_frame,
    looks_like_bayer,
    probe_header,
    read_frame_bytes,
)


def colour_scene(height=240, width=320, seed=0) -> np.ndarray:
    """A smooth colour scene with sensor noise: channels differ, as on a real road."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    scene = np.stack([110 + 50 * np.sin(x / 23), 140 + 40 * np.cos(y / 17), 90 + 45 * np.sin((x + y) / 31)], -1)
    return np.clip(scene + rng.normal(0, 6, scene.shape), 0, 255).astype(np.uint8)


def mosaic(scene: np.ndarray, red_gain=0.55, blue_gain=0.7) -> np.ndarray:
    """RGGB raw data of a BGR scene, without white balance (as a sensor delivers it)."""
    raw = np.empty(scene.shape[:2], np.uint8)
    raw[0::2, 0::2] = scene[0::2, 0::2, 2] * red_gain
    raw[0::2, 1::2] = scene[0::2, 1::2, 1]
    raw[1::2, 0::2] = scene[1::2, 0::2, 1]
    raw[1::2, 1::2] = scene[1::2, 1::2, 0] * blue_gain
    return raw


def encode(image, ext=".png") -> bytes:
    ok, data = cv2.imencode(ext, image)
    assert ok
    return data.tobytes()


def png_header_only(width: int, height: int, bit_depth=8, colour_type=2) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk + struct.pack(">I", zlib.crc32(chunk))


def test_colour_jpeg_and_png_decode_to_bgr_of_the_same_size():
    scene = colour_scene()
    for ext in (".jpg", ".png"):
        data = encode(scene, ext)
        header = probe_header(data)
        assert (header.width, header.height, header.channels, header.bit_depth) == (320, 240, 3, 8)
        frame = decode_frame(data)
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert np.array_equal(decode_frame(encode(scene, ".png")), scene)  # lossless stays exact


def test_reduced_jpeg_decode_gives_ceil_of_the_size_and_png_stays_full():
    scene = colour_scene(243, 321)
    assert decode_frame(encode(scene, ".jpg"), reduction=2).shape == (122, 161, 3)
    assert decode_frame(encode(scene, ".jpg"), reduction=4).shape == (61, 81, 3)
    assert decode_frame(encode(scene, ".png"), reduction=2).shape == (243, 321, 3)


def test_greyscale_and_bgra_are_converted_exactly():
    scene = colour_scene()
    grey = cv2.cvtColor(scene, cv2.COLOR_BGR2GRAY)
    decoded = decode_frame(encode(grey, ".png"))
    assert decoded.shape == (240, 320, 3)
    assert all(np.array_equal(decoded[..., c], grey) for c in range(3))
    bgra = np.dstack([scene, np.full(scene.shape[:2], 77, np.uint8)])
    assert probe_header(encode(bgra)).channels == 4
    assert np.array_equal(decode_frame(encode(bgra)), scene)
    grey_jpeg = encode(grey, ".jpg")
    assert probe_header(grey_jpeg).channels == 1
    assert decode_frame(grey_jpeg).shape == (240, 320, 3)


def test_bayer_detection_separates_mosaics_from_grey_images():
    scene = colour_scene(seed=3)
    assert looks_like_bayer(mosaic(scene))
    assert not looks_like_bayer(cv2.cvtColor(scene, cv2.COLOR_BGR2GRAY))
    snow = np.clip(np.random.default_rng(1).normal(205, 12, (240, 320, 3)), 0, 255).astype(np.uint8)
    assert looks_like_bayer(mosaic(snow))  # a bright, nearly grey scene: raw data still is not balanced
    assert not looks_like_bayer(cv2.cvtColor(snow, cv2.COLOR_BGR2GRAY))
    assert not looks_like_bayer(np.random.default_rng(2).integers(0, 256, (240, 320), dtype=np.uint8))
    with pytest.raises(FrameError, match="Bayer.*demosaic.*COLOR_Bayer"):
        decode_frame(encode(mosaic(scene), ".png"))


def test_sixteen_bit_frames_are_refused_with_the_conversion_needed():
    scene16 = colour_scene().astype(np.uint16) * 257
    with pytest.raises(FrameError, match="16-bit PNG.*8 bits"):
        decode_frame(encode(scene16))
    raw16 = mosaic(colour_scene()).astype(np.uint16) * 257
    with pytest.raises(FrameError, match="16-bit single-channel.*demosaic.*8 bits"):
        decode_frame(encode(raw16))


def test_huge_header_is_refused_before_decoding(monkeypatch):
    data = png_header_only(100_000, 100_000) + b"\x00" * 64
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("decoder called for a refused frame"))
    with pytest.raises(FrameError, match="10000000000 pixels, over the limit"):
        decode_frame(data)
    with pytest.raises(FrameError, match="over the limit of 1000"):
        decode_frame(encode(colour_scene(40, 40)), max_pixels=1000)


def test_truncated_and_corrupt_files_are_errors_not_grey_frames():
    jpeg, png = encode(colour_scene(), ".jpg"), encode(colour_scene())
    for data, message in [
        (jpeg[: len(jpeg) * 2 // 3], "truncated JPEG"),
        (png[: len(png) // 2], "truncated PNG"),
        (jpeg[:1000], "truncated JPEG"),
        (b"\xff\xd8\xff\xe0" + b"\x00" * 10, "JPEG"),
        (png[:20], "truncated or corrupt PNG"),
        (b"this is a text file, not a frame\n", "not an image of a supported format"),
        (b"BM" + b"\x00" * 60, "corrupt BMP header"),
    ]:
        with pytest.raises(FrameError, match=message):
            decode_frame(data)
    # Complete files with broken tables or data: the decoder itself refuses them.
    broken_tables = bytearray(jpeg)
    start = broken_tables.index(b"\xff\xc4")  # Huffman table
    broken_tables[start + 4 : start + 40] = b"\xff" * 36
    broken_data = bytearray(png)
    broken_data[100:200] = bytes(100)  # inside IDAT: zlib stream and CRC broken
    for data, message in [(broken_tables, "JPEG"), (broken_data, "corrupt PNG data")]:
        with pytest.raises(FrameError, match=message):
            decode_frame(bytes(data))


def test_read_frame_bytes_reports_files_it_cannot_use(tmp_path):
    (tmp_path / "empty.jpg").write_bytes(b"")
    (tmp_path / "folder.jpg").mkdir()
    os.mkfifo(tmp_path / "pipe.jpg")
    os.symlink(tmp_path / "gone.jpg", tmp_path / "dangling.jpg")
    for name, message in [
        ("empty.jpg", "empty file"),
        ("folder.jpg", "directory"),
        ("pipe.jpg", "not a regular file"),
        ("dangling.jpg", "not found"),
    ]:
        with pytest.raises(FrameError, match=message):
            read_frame_bytes(tmp_path / name)
    locked = tmp_path / "locked.jpg"
    locked.write_bytes(encode(colour_scene(), ".jpg"))
    locked.chmod(0)
    if os.geteuid() != 0:  # root reads it anyway
        with pytest.raises(FrameError, match="permission denied"):
            read_frame_bytes(locked)
    original = type(locked).read_bytes

    def refuse(self):
        if self.name == "locked.jpg":
            raise PermissionError(13, "Permission denied")
        return original(self)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(type(locked), "read_bytes", refuse)
        with pytest.raises(FrameError, match="cannot read the file: permission denied"):
            read_frame_bytes(locked)
    (tmp_path / "big.jpg").write_bytes(b"\xff" * 2000)
    with pytest.raises(FrameError, match="more than the 1000"):
        read_frame_bytes(tmp_path / "big.jpg", max_bytes=1000)


def test_default_pixel_limit_admits_large_vehicle_cameras():
    assert frames.DEFAULT_MAX_PIXELS >= 3840 * 2160 * 4


@pytest.mark.parametrize("ext", [".tiff", ".bmp", ".webp", ".ppm", ".png"])
def test_every_eight_bit_colour_format_opencv_reads_is_accepted(ext):
    scene = colour_scene(241, 319)
    data = encode(scene, ext)
    header = probe_header(data)
    assert (header.width, header.height, header.bit_depth) == (319, 241, 8)
    frame = decode_frame(data, reduction=2)  # only JPEGs are decoded at reduced size
    expected = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert frame.shape == (241, 319, 3) and np.array_equal(frame, expected)
    if ext != ".webp":  # lossless formats give the scene back
        assert np.array_equal(frame, scene)
    with pytest.raises(FrameError, match="over the limit of 1000"):
        decode_frame(data, max_pixels=1000)


def test_grey_and_alpha_frames_of_other_formats_become_bgr():
    scene = colour_scene()
    grey = cv2.cvtColor(scene, cv2.COLOR_BGR2GRAY)
    for ext in (".pgm", ".tiff", ".bmp"):
        frame = decode_frame(encode(grey, ext))
        assert frame.shape == (240, 320, 3) and all(np.array_equal(frame[..., c], grey) for c in range(3)), ext
    bgra = np.dstack([scene, np.full(scene.shape[:2], 200, np.uint8)])
    for ext in (".tiff", ".webp"):
        data = encode(bgra, ext) if ext == ".tiff" else cv2.imencode(ext, bgra, [cv2.IMWRITE_WEBP_QUALITY, 101])[1]
        data = bytes(data)
        assert probe_header(data).channels == 4, ext
        assert np.array_equal(decode_frame(data), scene), ext


def test_sixteen_bit_tiff_and_pgm_and_raw_bayer_get_the_same_rows_as_png():
    scene16 = colour_scene().astype(np.uint16) * 257
    with pytest.raises(FrameError, match="16-bit TIFF frame.*8 bits.*bit depth minus 8"):
        decode_frame(encode(scene16, ".tiff"))
    raw = mosaic(colour_scene())
    for ext in (".tiff", ".pgm", ".png"):
        with pytest.raises(FrameError, match="16-bit single-channel.*demosaic.*bit depth minus 8"):
            decode_frame(encode(raw.astype(np.uint16) * 257, ext))
        with pytest.raises(FrameError, match="raw Bayer data; demosaic"):
            decode_frame(encode(raw, ext))
    # 12-bit data in a PGM says so in its header: the advice names the shift of 4.
    twelve = b"P5\n320 240\n4095\n" + (raw.astype(">u2") * 16).tobytes()
    with pytest.raises(FrameError, match=r"12-bit.*>> 4"):
        decode_frame(twelve)


def test_a_tiff_that_says_colour_filter_array_is_refused_as_raw_bayer():
    data = bytearray(encode(cv2.cvtColor(colour_scene(), cv2.COLOR_BGR2GRAY), ".tiff"))
    directory = struct.unpack_from("<I", data, 4)[0]
    for index in range(struct.unpack_from("<H", data, directory)[0]):
        entry = directory + 2 + 12 * index
        if struct.unpack_from("<H", data, entry)[0] == 262:  # PhotometricInterpretation
            struct.pack_into("<HHIHH", data, entry, 262, 3, 1, 32803, 0)
    with pytest.raises(FrameError, match="raw Bayer"):
        decode_frame(bytes(data))


def test_trailing_bytes_after_the_end_marker_are_accepted_and_cut_files_refused():
    scene = colour_scene()
    png = encode(scene)
    assert np.array_equal(decode_frame(png + b"\x00" * 100), scene)
    assert np.array_equal(decode_frame(png + bytes(range(256))), scene)
    for ext, message in [
        (".png", "truncated PNG"),
        (".bmp", "truncated BMP"),
        (".ppm", "truncated PPM"),
        (".webp", "truncated WebP"),
    ]:
        data = encode(scene, ext)
        with pytest.raises(FrameError, match=message):
            decode_frame(data[: len(data) * 2 // 3])
    for data, message in [
        (b"II*\x00\x08\x00\x00\x00\x40\x00", "corrupt TIFF"),
        (b"II*\x00\xff\xff\x00\x00", "TIFF"),
        (b"RIFF\x10\x00\x00\x00WEBPVP8 " + b"\x00" * 20, "corrupt WebP"),
        (b"P6\n12 x\n255\n", "PPM/PGM header"),
        (b"P4\n8 8\n" + bytes(8), "1-bit PBM"),
        (b"II+\x00" + bytes(12), "BigTIFF"),
    ]:
        with pytest.raises(FrameError, match=message):
            decode_frame(data)
