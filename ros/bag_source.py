"""A bag replayed as a siwnet-stream source: its image messages in bag order, at their stamps.

The header stamp is the frame's capture time (its record's capture_utc, and the stamp of
its RoadFriction message); the position from the first stamp paces a real-time replay as
the drive was recorded. A message that gives no frame becomes an error record, as a corrupt
frame of a camera does; the end of the bag ends the stream.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from siwnet.calibration.calibration import FrameError
from siwnet.ros.bags import BagInput
from siwnet.runtime import frames
from siwnet.stream.captured_frame import CapturedFrame, EndOfStreamError, SourceError

KEPT_STAMPS = 4096  # frames whose stamps stay known for the outputs: far more than are ever in flight


class FrameStamps:
    """(stamp in ns, frame_id) of the frames a source handed out, by their index in the stream."""

    def __init__(self):
        self._stamps: OrderedDict[int, tuple[int, str]] = OrderedDict()
        self._count = 0

    def add(self, stamp_ns: int, frame_id: str) -> None:
        self._stamps[self._count] = (stamp_ns, frame_id)
        self._count += 1
        while len(self._stamps) > KEPT_STAMPS:
            self._stamps.popitem(last=False)

    def get(self, index: int | None) -> tuple[int, str] | None:
        return None if index is None else self._stamps.get(index)


class BagSource:
    """The image messages of one bag topic, read one at a time (see the module docstring)."""

    finite = True
    recorded = True  # the capture thread keeps the stamps, and measures frame age from the reading

    def __init__(
        self, bag: BagInput, max_pixels: int = frames.DEFAULT_MAX_PIXELS, expected_size: tuple[int, int] | None = None
    ):
        self.bag = bag
        self._read = bag.reader_of_frames(max_pixels, expected_size)
        self._messages = bag.feed(bag.items)
        self._first_ns: int | None = None
        self.stamps = FrameStamps()

    def read(self) -> CapturedFrame:
        try:
            _, frame = next(self._messages)
        except StopIteration:
            raise EndOfStreamError() from None
        if self._first_ns is None:
            self._first_ns = frame.stamp_ns
        times = dict(source_utc=frame.stamp_ns / 1e9, position_s=max(0.0, (frame.stamp_ns - self._first_ns) / 1e9))
        self.stamps.add(frame.stamp_ns, frame.frame_id)
        try:
            data = self._read(frame)
        except FrameError as error:
            return CapturedFrame(error=str(error), **times)
        if isinstance(data, np.ndarray):
            return CapturedFrame(image=data, **times)
        return CapturedFrame(data=data, **times)

    def reconnect(self) -> None:
        raise SourceError(f"{self.bag.path}: a bag cannot be reopened mid-way")

    def close(self) -> None:
        self._messages.close()
