"""The hand-over between the capture thread and the model: one slot, the newest frame wins.

The capture thread puts every frame it reads; a frame the model has not taken by then is
replaced and counted as dropped, so the model always starts on the newest frame and frame
age stays bounded however much faster the camera is. With keep_every_frame (video files
processed in full) put waits for the model to take the frame instead, and nothing is dropped.
Both sides block on one condition variable: nothing polls.
"""

from __future__ import annotations

import threading
import time

from siwnet.stream.captured_frame import CapturedFrame


class LatestFrame:
    def __init__(self, keep_every_frame: bool = False):
        self.keep_every_frame = keep_every_frame
        self._condition = threading.Condition()
        self._frame: CapturedFrame | None = None
        self._dropped_since_take = 0
        self._closed = False
        self.received = 0
        self.dropped = 0
        self.last_arrival_mono: float | None = None  # when the latest frame arrived, taken or not
        self.interval_s: float | None = None  # the source's time between frames, a running average

    def put(self, frame: CapturedFrame) -> None:
        with self._condition:
            while self.keep_every_frame and self._frame is not None and not self._closed:
                self._condition.wait()
            if self._closed:
                return
            if self._frame is not None:
                self._dropped_since_take += 1
                self.dropped += 1
            self._frame = frame
            self.received += 1
            if self.last_arrival_mono is not None:
                gap = frame.arrival_mono - self.last_arrival_mono
                self.interval_s = gap if self.interval_s is None else 0.9 * self.interval_s + 0.1 * gap
            self.last_arrival_mono = frame.arrival_mono
            self._condition.notify_all()

    def take(self, timeout: float | None) -> tuple[CapturedFrame | None, int]:
        """The newest frame not taken yet and the frames dropped since the last take, waiting
        up to timeout seconds; (None, 0) on timeout or once the slot is closed and empty."""
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        with self._condition:
            while self._frame is None and not self._closed:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None, 0
                self._condition.wait(remaining)
            frame, dropped = self._frame, self._dropped_since_take
            self._frame, self._dropped_since_take = None, 0
            self._condition.notify_all()
            return frame, dropped

    def drop(self) -> None:
        """Count a frame that was taken but set aside for a newer one."""
        with self._condition:
            self.dropped += 1

    def close(self) -> None:
        """No more frames: wakes both sides; a frame still in the slot can be taken."""
        with self._condition:
            self._closed = True
            self._condition.notify_all()

    @property
    def waiting(self) -> bool:
        """A frame is in the slot, ready for the model."""
        with self._condition:
            return self._frame is not None

    @property
    def ended(self) -> bool:
        """Closed and empty: the model loop has nothing more to wait for."""
        with self._condition:
            return self._closed and self._frame is None
