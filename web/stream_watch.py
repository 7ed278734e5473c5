"""What the stream page shows: the newest record, the last minutes of records, and the
annotated picture of the newest estimated frame, made only when a page asks for it.

The model loop hands every record to `StreamWatch.__call__` (run_stream's watch); that
keeps references and returns, so a stream with nobody watching pays a deque append per
record. Decoding, warping and drawing happen on the server's thread, at most once per frame
and at most MAX_RENDERS_PER_S times a second whatever the clients ask: a request that comes
sooner is answered when the interval is over, with a new picture if there is a newer frame
(drawn once for all the requests waiting) or the last one. So a page, or a script fetching
the frame in a loop, costs the model loop at most that many pictures and answers a second.
"""

from __future__ import annotations

import threading
import time
from collections import deque

import cv2
import numpy as np

from siwnet.batch.render import render_estimate, render_frame
from siwnet.stream.health import WITH_NUMBERS
from siwnet.stream.records import StreamRecord
from siwnet.web.http_server import WebRequestError

HISTORY_S = 600.0  # the plot's longest span
MAX_HISTORY = 60000  # 100 records a second for ten minutes
JPEG_QUALITY = 85
MAX_RENDERS_PER_S = 2.5  # the page's own pace (stream.js FRAME_MS): a client in a loop costs what a page costs


class StreamWatch:
    def __init__(self, estimator, history_s: float = HISTORY_S, max_renders_per_s: float = MAX_RENDERS_PER_S):
        self.estimator = estimator
        self.history_s = history_s
        self.render_interval_s = 1.0 / max_renders_per_s
        self._rendered_at = -float("inf")  # monotonic time the last picture was started
        self._history: deque[tuple[float, StreamRecord]] = deque(maxlen=MAX_HISTORY)
        self._lock = threading.Lock()
        self._estimated = None  # (record, frame) of the newest record with numbers
        self._render_lock = threading.Lock()
        self._picture: tuple[int, bytes] | None = None  # (seq, JPEG) of the last picture made
        self._closed = False
        self.renders = 0

    def __call__(self, record: StreamRecord, frame) -> None:
        now = time.monotonic()
        with self._lock:
            self._history.append((now, record))
            while self._history[0][0] < now - self.history_s:
                self._history.popleft()
            if record.status in WITH_NUMBERS and frame is not None:
                self._estimated = (record, frame)

    def latest(self) -> dict:
        """GET /api/latest: the newest record, as its JSON line reads."""
        with self._lock:
            if not self._history:
                raise WebRequestError("no record yet", 503)
            return self._history[-1][1].as_dict()

    def history(self, after: int = -1) -> dict:
        """GET /api/history?after=SEQ: the records after SEQ within the span, each with `t`, when it
        came (this host's monotonic clock, seconds), and `now` on the same clock."""
        with self._lock:
            items = [(t, record) for t, record in self._history if record.seq > after]
            estimated = self._estimated[0].seq if self._estimated is not None else None
        return {
            "now": round(time.monotonic(), 3),
            "span_s": self.history_s,
            "estimated_seq": estimated,
            "interval_level": self.estimator.contract.interval_level,
            "records": [{**record.as_dict(), "t": round(t, 3)} for t, record in items],
        }

    def frame_jpeg(self) -> bytes:
        """GET /api/frame.jpg: the newest estimated frame with its ROI, BEV and gauge (batch/render.py)."""
        with self._lock:
            newest = self._estimated
        if newest is None:
            raise WebRequestError("no frame estimated yet", 404)
        with self._render_lock:
            wait = self._rendered_at + self.render_interval_s - time.monotonic()
        if wait > 0:  # sooner than the limit: answered at its pace, on this request's own thread
            time.sleep(wait)
            with self._lock:
                newest = self._estimated
        record, frame = newest
        with self._render_lock:
            if self._closed:
                raise WebRequestError("the stream has stopped", 503)
            now = time.monotonic()
            if self._picture is None or (
                self._picture[0] != record.seq and now - self._rendered_at >= self.render_interval_s
            ):
                self._rendered_at = now
                self._picture = (record.seq, self._render(record, frame))
                self.renders += 1
            return self._picture[1]

    def _render(self, record: StreamRecord, frame) -> bytes:
        estimator = self.estimator
        image = frame.image if frame.image is not None else estimator.decode(frame.data)
        bev = estimator.shown_bev(image, estimator.warp(image))
        level = estimator.contract.interval_level
        if estimator.calibration is not None:
            picture = render_frame(image, bev, record.estimate, estimator.calibration, level)
        else:  # a BEV camera: the whole frame is the ROI
            height, width = image.shape[:2]
            corners = np.array([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], np.float64)
            picture = render_estimate(image, corners, bev, record.estimate, level)
        return cv2.imencode(".jpg", picture, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1].tobytes()

    def close(self) -> None:
        """Wait for a picture being drawn and draw no more: OpenCV's and onnxruntime's threads
        must be idle when the process exits, or their teardown aborts it."""
        with self._render_lock:
            self._closed = True
