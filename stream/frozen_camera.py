"""A frozen camera: the same frame again and again (a hung ISP or capture driver), told from a still scene.

A live sensor never gives the same frame twice, even of a scene where nothing moves: its
noise changes every pixel's low bits, and with them every JPEG's bytes. So the same bytes
(for sources that hand over encoded frames) or the same pixels (for decoded ones: every
fourth pixel of every fourth row) in
consecutive frames the model takes mean the picture is no longer live. Once that has
lasted longer than frozen_after_s, each frame the model takes gets a `stale` record with
the reason instead of an estimate of an old picture, until the frames change.
"""

from __future__ import annotations

import numpy as np

from siwnet.stream.captured_frame import CapturedFrame
from siwnet.stream.health import STALE
from siwnet.stream.records import StreamRecord, round_ms, utc_text


class FrozenCamera:
    """How long the frames the model takes have been the same one."""

    def __init__(self, frozen_after_s: float):
        self.frozen_after_s = frozen_after_s
        self._previous: bytes | np.ndarray | None = None
        self._since: float | None = None  # when the current picture first came

    def frozen_for(self, frame: CapturedFrame) -> float | None:
        """Seconds the same picture has lasted, where that is longer than frozen_after_s; else None.

        Time is the video file's own position where it has one, else the capture time.
        """
        if frame.error is not None:
            return None
        content = frame.data if frame.data is not None else _pixels(frame.image)
        when = frame.position_s if frame.position_s is not None else frame.capture_mono
        if content is None or self._previous is None or not _same(content, self._previous):
            self._previous, self._since = _kept(content), when
            return None
        lasted = when - self._since
        return lasted if lasted > self.frozen_after_s else None


def _same(content, previous) -> bool:
    if isinstance(content, bytes) or isinstance(previous, bytes):
        return isinstance(content, bytes) and content == previous
    return content.shape == previous.shape and np.array_equal(content, previous)


def _kept(content):
    # A decoded image may be a buffer the source fills again: keep a copy of it.
    return content.copy() if isinstance(content, np.ndarray) else content


def _pixels(image: np.ndarray | None) -> np.ndarray | None:
    """Every fourth pixel of every fourth row: a sixteenth of a live frame still differs in
    thousands of pixels' noise, and is cheap to keep and compare."""
    return None if image is None else image[::4, ::4]


def frozen_record(seq: int, frame: CapturedFrame, lasted_s: float, dropped: int, now_mono: float) -> StreamRecord:
    """The `stale` record of a frame that repeats the picture of lasted_s seconds ago; no numbers."""
    return StreamRecord(
        seq=seq,
        status=STALE,
        frame=frame.index,
        capture_utc=utc_text(frame.capture_utc),
        capture_mono=round(frame.capture_mono, 6),
        time_source=frame.time_source,
        position_s=frame.position_s,
        age_ms=round_ms(now_mono - frame.capture_mono),
        dropped=dropped,
        error=f"camera frozen: the same frame for {lasted_s:.1f} s",
    )
