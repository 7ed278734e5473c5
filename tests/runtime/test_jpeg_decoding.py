"""Strict JPEG decoding through libjpeg-turbo: OpenCV's pixels exactly, corrupt data refused."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from siwnet.calibration.calibration import DECODE_REDUCTIONS
from siwnet.runtime import jpeg_decoding
from siwnet.runtime.frames import FrameError, decode_frame

pytest.importorskip("simplejpeg")

REDUCED = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}


def opencv_decode(data: bytes, reduction: int = 1) -> np.ndarray:
    """The frame as OpenCV decodes it (the decode path before libjpeg-turbo was called directly)."""
    buffer = np.frombuffer(data, np.uint8)
    grey = cv2.imdecode(buffer, cv2.IMREAD_GRAYSCALE)
    if cv2.imdecode(buffer, cv2.IMREAD_UNCHANGED).ndim == 2:
        return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    return cv2.imdecode(buffer, REDUCED[reduction] | cv2.IMREAD_IGNORE_ORIENTATION)


def encode(image: np.ndarray, *params: int) -> bytes:
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90, *params])
    assert ok
    return data.tobytes()


@pytest.fixture(scope="module")
def example_jpegs(repo_root) -> list[bytes]:
    return [path.read_bytes() for path in sorted((repo_root / "examples" / "frames").glob("*.jpg"))]


@pytest.fixture(scope="module")
def variants(example_jpegs) -> dict[str, bytes]:
    """One example frame, cut to an odd size (partial MCUs), in every layout a camera may write."""
    frame = cv2.imdecode(np.frombuffer(example_jpegs[0], np.uint8), cv2.IMREAD_COLOR)[100:743, 7:1308]
    return {
        "4:4:4": encode(frame, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444),
        "4:2:2": encode(frame, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_422),
        "4:2:0": encode(frame, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420),
        "4:4:0": encode(frame, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_440),
        "4:1:1": encode(frame, cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_411),
        "progressive": encode(frame, cv2.IMWRITE_JPEG_PROGRESSIVE, 1),
        "progressive 4:4:4": encode(
            frame,
            cv2.IMWRITE_JPEG_PROGRESSIVE,
            1,
            cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
            cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
        ),
        "restart markers": encode(frame, cv2.IMWRITE_JPEG_RST_INTERVAL, 7),
        "optimised tables": encode(frame, cv2.IMWRITE_JPEG_OPTIMIZE, 1),
        "grey": encode(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)),
    }


def test_example_frames_decode_to_opencvs_pixels_at_every_scale(example_jpegs):
    assert jpeg_decoding.DECODER == jpeg_decoding.LIBJPEG_TURBO
    for data in example_jpegs:
        for reduction in DECODE_REDUCTIONS:
            frame = decode_frame(data, reduction)
            expected = opencv_decode(data, reduction)
            assert frame.shape == expected.shape and frame.dtype == np.uint8
            assert np.array_equal(frame, expected), reduction


def test_every_layout_decodes_to_opencvs_pixels_at_every_scale(variants):
    for name, data in variants.items():
        for reduction in DECODE_REDUCTIONS:
            frame = decode_frame(data, reduction)
            expected = opencv_decode(data, reduction)  # grey frames: always full size, as BGR
            assert frame.shape == expected.shape, (name, reduction)
            assert int(np.abs(frame.astype(int) - expected).max()) == 0, (name, reduction)
    assert decode_frame(variants["grey"]).shape == (643, 1301, 3)
    assert decode_frame(variants["4:2:0"], 2).shape == (322, 651, 3)


def test_decode_into_a_preallocated_buffer(example_jpegs):
    out = np.zeros((1024, 1920, 3), np.uint8)
    frame = decode_frame(example_jpegs[1], out=out)
    assert frame is out or np.shares_memory(frame, out)
    assert np.array_equal(out, opencv_decode(example_jpegs[1]))
    half = np.zeros((512, 960, 3), np.uint8)
    assert np.shares_memory(decode_frame(example_jpegs[2], 2, out=half), half)
    assert np.array_equal(half, opencv_decode(example_jpegs[2], 2))
    wrong = np.zeros((10, 10, 3), np.uint8)  # not the frame's shape: a new array, same pixels
    assert np.array_equal(decode_frame(example_jpegs[1], out=wrong), out) and not wrong.any()


def test_corrupt_truncated_and_padded_frames(example_jpegs):
    data = example_jpegs[0]
    half = len(data) // 2
    for broken, reason in [
        (data[:half] + b"\xff\xd9", "premature end of data segment"),
        (data[:half], "(?i)premature end|truncated"),
        (data[:-2], "(?i)premature end|truncated"),  # every scan byte, but no end-of-image marker
        (data[:half] + b"\x00\x17\x2a" * 40 + data[half:], "(?i)corrupt JPEG data|extraneous|premature|huffman"),
    ]:
        with pytest.raises(FrameError, match=reason):
            decode_frame(broken)
    # Bytes after the end-of-image marker, as capture buffers leave them, are not part of the frame.
    clean = decode_frame(data)
    for tail in (b"\x00" * 63, b"\x00" * 100, bytes(range(256)) * 8, b"\xff\xd8\xff\xe0junk"):
        assert np.array_equal(decode_frame(data + tail), clean)


def test_a_progressive_frame_with_too_many_scans_is_refused_before_decoding(example_jpegs, monkeypatch):
    frame = cv2.imdecode(np.frombuffer(example_jpegs[0], np.uint8), cv2.IMREAD_COLOR)
    data = encode(frame, cv2.IMWRITE_JPEG_PROGRESSIVE, 1)
    assert jpeg_decoding.check_structure(data) == 10
    last_scan = data.rindex(b"\xff\xda")
    bomb = data[:last_scan] + data[last_scan:-2] * (jpeg_decoding.MAX_SCANS + 5) + b"\xff\xd9"
    monkeypatch.setattr(jpeg_decoding.simplejpeg, "decode_jpeg", lambda *a, **k: pytest.fail("decoded"))
    with pytest.raises(FrameError, match=f"more than {jpeg_decoding.MAX_SCANS} scans.*decode work limit"):
        decode_frame(bomb)
    # FF DA bytes inside an application segment are no scans: such a frame is walked and decoded.
    monkeypatch.undo()
    padded = data[:2] + b"\xff\xe9\x03\x22" + b"\xff\xda" * 400 + data[2:]
    assert np.array_equal(decode_frame(padded), decode_frame(data))


def test_opencv_fallback_gives_the_same_pixels_and_still_refuses_truncation(example_jpegs, variants, monkeypatch):
    strict = {name: decode_frame(data, 2) for name, data in variants.items()}
    monkeypatch.setattr(jpeg_decoding, "DECODER", jpeg_decoding.OPENCV)
    for name, data in variants.items():
        assert np.array_equal(decode_frame(data, 2), strict[name]), name
    data = example_jpegs[0]
    for broken in (data[: len(data) // 2], data[:-2], data[:700]):
        with pytest.raises(FrameError, match="truncated JPEG"):
            decode_frame(broken)
    assert np.array_equal(decode_frame(data + b"\x00" * 100), decode_frame(data))


def test_without_simplejpeg_the_runtime_decodes_through_opencv_and_says_so(run_without_torch, repo_root, tmp_path):
    result = run_without_torch(f"""
        import sys
        class NoSimplejpeg:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] == 'simplejpeg':
                    raise ImportError('simplejpeg is not installed here', name=name)
        sys.meta_path.insert(0, NoSimplejpeg())
        from siwnet.commands.infer import main
        sys.exit(main([{str(repo_root / "examples" / "frames" / "000001.jpg")!r}, '-o', {str(tmp_path / "r.csv")!r},
                       '--int8']))
    """)
    assert result.returncode == 0, result.stderr
    warnings = [line for line in result.stderr.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "simplejpeg is not installed" in warnings[0] and "OpenCV" in warnings[0]
    assert ",ok," in (tmp_path / "r.csv").read_text()
