"""The capture thread: reads the source without pause into the newest-frame slot.

It numbers the frames, stamps their capture times, paces a video file at its own fps when
asked (as a camera would deliver it), and when a live source fails it reconnects with
exponential backoff, for as long as the stream runs; the model loop meanwhile writes
`stale` records that carry the reason (`problem`). The backoff starts again from its shortest
wait only once a frame has been read, not on a connection alone: a camera that accepts
connections and then fails at once is not hammered.
"""

from __future__ import annotations

import threading
import time

from siwnet.stream.captured_frame import CapturedFrame, EndOfStreamError, SourceError, describe_error
from siwnet.stream.latest_frame import LatestFrame


class Backoff:
    """Waits between reconnection attempts: initial_s, doubling up to maximum_s."""

    def __init__(self, initial_s: float = 0.25, maximum_s: float = 5.0):
        self.initial_s, self.maximum_s = initial_s, maximum_s
        self._next = initial_s

    def next(self) -> float:
        delay, self._next = self._next, min(self._next * 2, self.maximum_s)
        return delay

    def reset(self) -> None:
        self._next = self.initial_s


class CaptureThread(threading.Thread):
    def __init__(
        self, source, slot: LatestFrame, stop: threading.Event, realtime: bool = False, backoff: Backoff | None = None
    ):
        super().__init__(name="siwnet-capture", daemon=True)  # a read blocked in a driver must not hold the exit
        self.source = source
        self.slot = slot
        self.stop = stop
        self.realtime = realtime
        self.backoff = backoff or Backoff()
        self.reconnects = 0
        self.problem: str | None = None  # why no frames arrive, while reconnecting
        self.failure: str | None = None  # an unexpected error that ended the capture
        self._index = 0
        self._pace_start: float | None = None

    def run(self) -> None:
        try:
            while not self.stop.is_set():
                try:
                    frame = self.source.read()
                except EndOfStreamError:
                    return
                except SourceError as error:
                    self._reconnect(str(error))
                    continue
                if frame is not None:
                    self._hand_over(frame)
        except Exception as error:  # a bug or a decoder crash: say so in the stale records and end the stream
            self.failure = f"the capture stopped ({type(error).__name__}: {describe_error(error)})"
            self.problem = self.failure
        finally:
            self.slot.close()
            self.source.close()

    def _hand_over(self, frame: CapturedFrame) -> None:
        if self.realtime and frame.position_s is not None:
            now = time.monotonic()
            if self._pace_start is None:
                self._pace_start = now - frame.position_s
            delay = self._pace_start + frame.position_s - now
            if delay > 0 and self.stop.wait(delay):
                return
        frame.index = self._index
        self._index += 1
        frame.arrival_mono, arrival_utc = time.monotonic(), time.time()
        if frame.source_utc is not None and getattr(self.source, "recorded", False):
            # A recording's stamps are its own time (long past): its frames' age counts from their reading.
            frame.capture_utc, frame.capture_mono, frame.time_source = frame.source_utc, frame.arrival_mono, "source"
        elif frame.source_utc is not None:
            # A clock ahead of ours would put the capture in the future: no later than the arrival.
            source_utc = min(frame.source_utc, arrival_utc)
            frame.capture_utc = source_utc
            frame.capture_mono = frame.arrival_mono - (arrival_utc - source_utc)
            frame.time_source = "source"
        else:
            frame.capture_utc, frame.capture_mono = arrival_utc, frame.arrival_mono
        self.problem = None
        if frame.error is None:
            self.backoff.reset()
        self.slot.put(frame)

    def _reconnect(self, reason: str) -> None:
        self.problem = reason
        self.source.close()
        while not self.stop.is_set():
            if self.stop.wait(self.backoff.next()):
                return
            try:
                self.source.reconnect()
            except SourceError as error:
                self.problem = f"{reason}; reconnecting: {error}"
                continue
            self.reconnects += 1
            self._pace_start = None
            return
