"""The newest-frame slot: the newest frame wins and drops are counted; keep_every_frame drops nothing."""

import threading
import time

from siwnet.stream.latest_frame import LatestFrame
from siwnet.stream.sources import CapturedFrame


def frame(index: int) -> CapturedFrame:
    return CapturedFrame(data=b"x", index=index, arrival_mono=time.monotonic())


def test_the_newest_frame_wins_and_the_replaced_ones_are_counted():
    slot = LatestFrame()
    for index in range(4):
        slot.put(frame(index))
    taken, dropped = slot.take(timeout=0)
    assert (taken.index, dropped) == (3, 3)
    assert slot.take(timeout=0.01) == (None, 0)  # nothing newer: the same frame is never given twice
    slot.put(frame(4))
    taken, dropped = slot.take(timeout=0)
    assert (taken.index, dropped, slot.received, slot.dropped) == (4, 0, 5, 3)


def test_keep_every_frame_makes_the_reader_wait_for_the_model():
    slot = LatestFrame(keep_every_frame=True)
    writer = threading.Thread(target=lambda: [slot.put(frame(i)) for i in range(5)])
    writer.start()
    taken = []
    while len(taken) < 5:
        item, dropped = slot.take(timeout=5)
        assert dropped == 0
        taken.append(item.index)
    writer.join(5)
    assert taken == [0, 1, 2, 3, 4] and slot.dropped == 0


def test_a_closed_slot_gives_its_last_frame_then_ends_and_wakes_a_waiting_model():
    slot = LatestFrame()
    slot.put(frame(0))
    slot.close()
    assert slot.take(timeout=0)[0].index == 0
    assert slot.ended and slot.take(timeout=5) == (None, 0)
    waiting = LatestFrame()
    threading.Timer(0.05, waiting.close).start()
    started = time.monotonic()
    assert waiting.take(timeout=30) == (None, 0)
    assert time.monotonic() - started < 10  # woken by close, not by the timeout


def test_a_frame_older_than_half_the_camera_interval_waits_for_the_next_one():
    from siwnet.stream.loop import _fresher

    slot = LatestFrame()
    now = time.monotonic()
    for index in range(3):  # a camera at 1 fps: frames 1 s apart, the last one 0.7 s old
        slot.put(CapturedFrame(data=b"x", index=index, arrival_mono=now - 2.7 + index))
    old, dropped = slot.take(timeout=0)
    threading.Timer(0.05, lambda: slot.put(CapturedFrame(data=b"x", index=3, arrival_mono=time.monotonic()))).start()
    newer, dropped = _fresher(slot, old, dropped, time.monotonic())
    assert (newer.index, dropped, slot.dropped) == (3, 3, 3)  # frames 0, 1 and the set-aside 2

    young = CapturedFrame(data=b"x", index=4, arrival_mono=time.monotonic())
    assert _fresher(slot, young, 0, time.monotonic()) == (young, 0)  # just arrived: taken as it is
