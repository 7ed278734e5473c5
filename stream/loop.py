"""The model loop: the newest frame when the model is free, one record per result, out to every output.

    summary = run_stream(estimator, source, [JsonLinesOutput(None)], StreamOptions(rate_hz=5), stop)

The capture thread fills the newest-frame slot; this loop takes from it, decodes (when the
source gave bytes), warps and estimates on its own thread, and sends the record to each
output before it looks at the stop flag again, so a stop never cuts a record in half. A
frame already older than half the camera's frame interval is set aside for the next one
(see _fresher), which keeps frame age near the work's own time when the model is about as
fast as the camera. It
sleeps on the slot's condition or on the stop event between frames, never spins: with
--rate it waits for the next slot of time, leaving the cores to the rest of the vehicle.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace

from siwnet.runtime.estimate import Estimate
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.fusion import DriveFilter
from siwnet.runtime.latency import LatencyHistogram
from siwnet.stream.capture import Backoff, CaptureThread
from siwnet.stream.captured_frame import CapturedFrame
from siwnet.stream.frozen_camera import FrozenCamera, frozen_record
from siwnet.stream.health import ERROR, LATE, STALE, WITH_NUMBERS, HealthPolicy, StaleClock
from siwnet.stream.latest_frame import LatestFrame
from siwnet.stream.records import StreamRecord, round_ms, utc_text


@dataclass(frozen=True)
class StreamOptions:
    rate_hz: float | None = None  # at most this many estimates per second
    every_frame: bool = False  # a video file's every frame, none dropped
    realtime: bool = False  # a video file paced at its own fps
    duration_s: float | None = None
    smooth_s: float | None = None  # fuse each estimate with those of the last smooth_s seconds
    frozen_after_s: float = 1.0  # the same frame for longer than this: stale records (frozen_camera.py)
    policy: HealthPolicy = HealthPolicy()
    backoff: Backoff = field(default_factory=Backoff)


@dataclass
class StreamSummary:
    records: int = 0
    estimates: int = 0  # ok and late
    late: int = 0
    errors: int = 0
    stale: int = 0
    received: int = 0
    dropped: int = 0
    reconnects: int = 0
    seconds: float = 0.0
    capture_failure: str | None = None
    frame_age: LatencyHistogram = field(default_factory=LatencyHistogram)
    latency: LatencyHistogram = field(default_factory=LatencyHistogram)

    def count(self, record: StreamRecord) -> None:
        self.records += 1
        if record.status in WITH_NUMBERS:
            self.estimates += 1
            self.late += record.status == LATE
            self.frame_age.add(record.age_ms / 1000.0)
            self.latency.add(record.latency_ms / 1000.0)
        elif record.status == ERROR:
            self.errors += 1
        elif record.status == STALE:
            self.stale += 1

    def describe(self) -> str:
        def ms(histogram: LatencyHistogram, q: float) -> str:
            value = histogram.quantile(q)
            return "-" if math.isnan(value) else f"{value * 1000:.1f}"

        rate = self.estimates / self.seconds if self.seconds > 0 else 0.0
        share = f" ({100.0 * self.dropped / self.received:.1f}%)" if self.received else ""
        return (
            f"{self.estimates} estimates ({self.late} late) in {self.seconds:.1f} s, {rate:.2f}/s; "
            f"{self.errors} errors, {self.stale} stale records, {self.reconnects} reconnects; "
            f"{self.dropped} of {self.received} frames dropped{share}; "
            f"frame age p50 {ms(self.frame_age, 0.5)} ms p99 {ms(self.frame_age, 0.99)} ms; "
            f"latency p50 {ms(self.latency, 0.5)} ms p99 {ms(self.latency, 0.99)} ms"
        )


def run_stream(
    estimator: FrictionEstimator, source, outputs: list, options: StreamOptions, stop: threading.Event, watch=None
) -> StreamSummary:
    """Run until stop is set, the duration is over or a video file ends; the summary of the run.

    An output's exception (OutputError, BrokenPipeError) ends the run and is raised after the
    capture thread was told to stop. `watch(record, frame)`, if given, is handed each record
    after the outputs, with the CapturedFrame it describes (None for a stale record); it must
    return at once (siwnet.web.stream_watch keeps the newest and renders only when asked).
    """
    slot = LatestFrame(keep_every_frame=options.every_frame)
    capture = CaptureThread(source, slot, stop, realtime=options.realtime, backoff=options.backoff)
    summary = StreamSummary()
    start = time.monotonic()
    deadline = math.inf if options.duration_s is None else start + options.duration_s
    period = 1.0 / options.rate_hz if options.rate_hz else 0.0
    next_estimate = start
    stale = StaleClock(options.policy.stale_after_s, start)
    last_frame: int | None = None
    contract = estimator.contract
    frozen = FrozenCamera(options.frozen_after_s)
    fuse = (
        DriveFilter(options.smooth_s, level=contract.interval_level, grip_from_friction=contract.grip_from_friction)
        if options.smooth_s
        else None
    )
    capture.start()

    unchecked = not getattr(estimator, "self_tested", True)
    tracks = getattr(estimator, "tracks", None) is not None  # every record of the run has the track keys

    def send(record: StreamRecord, frame: CapturedFrame | None = None) -> None:
        if unchecked:  # --skip-self-test: every record says so
            record = replace(record, self_test_skipped=True)
        if tracks:
            record = replace(record, tracks=True)
        for output in outputs:
            output.send(record)
        summary.count(record)
        if watch is not None:
            watch(record, frame)

    try:
        while not stop.is_set():
            now = time.monotonic()
            if now >= deadline:
                break
            stale.frame_arrived(slot.last_arrival_mono)
            # A frame waiting in the slot means the source is alive, only the model was busy.
            stale_due = stale.due(now)
            if stale_due and not slot.waiting:
                if slot.ended:
                    break
                send(_stale_record(summary.records, last_frame, stale.silence_s(now), capture.problem))
                if fuse is not None:
                    fuse.reset()  # a silent source is a gap: the next estimate starts afresh
                stale.stale_emitted(now)
                continue
            wake = deadline if stale_due else min(deadline, stale.due_at())
            if now < next_estimate:  # --rate: idle until the next estimate may start
                stop.wait(min(next_estimate, wake) - now)
                continue
            frame, dropped = slot.take(timeout=wake - now)
            if frame is None:
                if slot.ended:
                    break
                continue
            taken = time.monotonic()
            if not options.every_frame:
                frame, dropped = _fresher(slot, frame, dropped, taken)
            if period:
                next_estimate = taken + period
            last_frame = frame.index
            if (lasted := frozen.frozen_for(frame)) is not None:
                send(frozen_record(summary.records, frame, lasted, dropped, time.monotonic()))
                if fuse is not None:
                    fuse.reset()
                continue
            send(_frame_record(summary.records, estimator, frame, dropped, options.policy, fuse), frame)
    finally:
        stop.set()
        slot.close()
        capture.join(timeout=2.0)
        summary.seconds = time.monotonic() - start
        summary.received = slot.received
        summary.dropped = slot.dropped
        summary.reconnects = capture.reconnects
        summary.capture_failure = capture.failure
    return summary


def _fresher(slot: LatestFrame, frame: CapturedFrame, dropped: int, now: float) -> tuple[CapturedFrame, int]:
    """The next frame instead of this one when this one is older than half the camera's frame
    interval: the next is then due sooner than this one is old, so waiting for it gives a
    result whose frame is younger, and the newest result is younger on average too, at the
    cost of at most half an interval of the model's time."""
    interval = slot.interval_s
    if interval is None:
        return frame, dropped
    wait = frame.arrival_mono + interval - now
    if not 0 < wait < now - frame.arrival_mono:
        return frame, dropped
    newer, skipped = slot.take(timeout=wait + interval / 4)  # a little slack for the camera's jitter
    if newer is None:
        return frame, dropped
    slot.drop()
    return newer, dropped + skipped + 1


def estimate_frame(estimator: FrictionEstimator, frame: CapturedFrame) -> Estimate:
    """Decode (when the source gave bytes), check, warp and estimate one frame; ValueError with the reason
    when it cannot be used, including a model output that is not a number."""
    if frame.error is not None:
        raise ValueError(frame.error)
    image, scale = estimator.check_frame(
        frame.image if frame.image is not None else estimator.decode(frame.data), frame.data
    )
    estimate = estimator.estimate_bevs(estimator.warp(image)[None], picture_scales=[scale])[0]
    if estimate.problem is not None:
        raise ValueError(f"the model's output cannot be used: {estimate.problem}")
    return estimate


def _frame_record(
    seq: int,
    estimator: FrictionEstimator,
    frame: CapturedFrame,
    dropped: int,
    policy: HealthPolicy,
    fuse: DriveFilter | None = None,
) -> StreamRecord:
    started = time.monotonic()
    estimate, error = None, ""
    try:
        estimate = estimate_frame(estimator, frame)
        if fuse is not None:
            # A video file's own clock where it has one, so that --every-frame fuses at the file's pace.
            estimate = fuse.update(estimate, frame.position_s if frame.position_s is not None else frame.capture_mono)
    except ValueError as reason:  # FrameError, bad output: said to the user
        error = str(reason)
    except Exception as reason:  # an unexpected decoder or session failure must not end the stream
        error = f"could not estimate this frame ({type(reason).__name__}: {reason})"
    finished = time.monotonic()
    age = finished - frame.capture_mono
    times = dict(
        seq=seq,
        frame=frame.index,
        capture_utc=utc_text(frame.capture_utc),
        capture_mono=round(frame.capture_mono, 6),
        time_source=frame.time_source,
        position_s=frame.position_s,
        age_ms=round_ms(age),
        latency_ms=round_ms(finished - started),
        dropped=dropped,
    )
    if estimate is None:
        if fuse is not None:
            fuse.reset()
        return StreamRecord(status=ERROR, error=error, **times)
    return StreamRecord(status=policy.status(age), estimate=estimate, **times)


def _stale_record(seq: int, last_frame: int | None, silence_s: float, problem: str | None) -> StreamRecord:
    reason = f"no frame for {silence_s:.1f} s" + (f": {problem}" if problem else "")
    return StreamRecord(
        seq=seq,
        status=STALE,
        frame=last_frame,
        capture_utc=None,
        capture_mono=None,
        time_source=None,
        position_s=None,
        age_ms=round_ms(silence_s),
        error=reason,
    )
