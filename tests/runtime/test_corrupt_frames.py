"""Seeded fuzzing of real frames: damage a decoder can see makes an error row, never an ok row.

Mutations of the example frames (1920x1024, the bundled camera): bit flips, truncations,
truncations with an end-of-image marker appended, and inserted bytes, as storage and
transfer damage frames. Truncated frames must all be error rows, and every frame for which
libjpeg reports damage (OpenCV's decode prints its warning and returns a picture anyway)
must be an error row. JPEG has no checksum, so damage inside the scan data that the
Huffman decoder resynchronises after stays invisible to every decoder; how often that
happens and what it does to the friction is measured by benchmarks/corrupt_frames.py
(docs/inference.md, Frame files).
"""

from __future__ import annotations

import random

import cv2
import numpy as np
import pytest

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import DEFAULT_INT8_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.frames import FrameError

pytest.importorskip("simplejpeg")

KINDS = ("bit flip", "truncation", "truncation + FF D9", "inserted bytes")
MUTATIONS_PER_KIND = 60


@pytest.fixture(scope="module")
def estimator():
    return FrictionEstimator(DEFAULT_INT8_MODEL, DEFAULT_CAMERA, threads=2)


@pytest.fixture(scope="module")
def clean_frames(repo_root) -> list[bytes]:
    return [path.read_bytes() for path in sorted((repo_root / "examples" / "frames").glob("*.jpg"))[:4]]


def test_truncated_frames_are_always_error_rows(estimator, clean_frames, damaged_jpeg):
    rng = random.Random(12)
    for kind in ("truncation", "truncation + FF D9"):
        for index in range(MUTATIONS_PER_KIND):
            with pytest.raises(FrameError):  # truncated, premature end, or a header cut short
                estimator.decode(damaged_jpeg(clean_frames[index % len(clean_frames)], kind, rng))


@pytest.mark.slow
def test_every_frame_libjpeg_reports_as_damaged_is_an_error_row(estimator, clean_frames, capfd, damaged_jpeg):
    rng = random.Random(16)
    clean = [estimator.decode(data) for data in clean_frames]
    refused = 0
    for kind in KINDS:
        for index in range(MUTATIONS_PER_KIND):
            which = index % len(clean_frames)
            damaged = damaged_jpeg(clean_frames[which], kind, rng)
            capfd.readouterr()
            cv2.imdecode(np.frombuffer(damaged, np.uint8), cv2.IMREAD_COLOR)
            warned = any(
                word in capfd.readouterr().err for word in ("Corrupt JPEG", "Premature end", "JPEG datastream")
            )
            try:
                frame = estimator.decode(damaged)
            except FrameError as error:
                refused += 1
                assert str(error) and "\n" not in str(error)
                continue
            assert not warned, (kind, index)  # libjpeg saw damage: this frame must not give an ok row
            assert frame.shape == clean[which].shape and frame.dtype == np.uint8
    assert refused >= 2 * MUTATIONS_PER_KIND  # at least every truncation
    assert capfd.readouterr().err == ""  # the strict decoder prints nothing: reasons go into the rows
