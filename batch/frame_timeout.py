"""The per-frame time limit of model runs (`siwnet-infer --frame-timeout`).

A model that never returns (a hostile or broken graph, a hung execution provider) must
not hang the run. Each model run gets its own onnxruntime RunOptions; one watchdog
thread sets its `terminate` flag once the run is over its limit (limit per frame x frames
in the batch), onnxruntime then ends that run with an error at its next node, and the
frames of the batch become error rows while the session serves the next batch. A run
that ignores the flag (a single operator that never ends) is reported as stuck: the
session cannot be recovered, and the caller stops the run.
"""

from __future__ import annotations

import contextlib
import itertools
import threading
import time
from collections.abc import Iterator

import onnxruntime as ort

DEFAULT_FRAME_TIMEOUT = 10.0  # seconds per frame; the bundled models need about 0.02 s
# After terminate is set, how long a run may take to end before its session counts as stuck.
STUCK_GRACE_SECONDS = 5.0


class StuckModelError(RuntimeError):
    """A model run went on past its limit and ignored the terminate flag."""


class FrameTimeout:
    """Watches model runs; `run(frames)` gives the RunOptions for one, and says afterwards
    whether it was cut off (`Watch.terminated`)."""

    def __init__(self, seconds_per_frame: float):
        if not seconds_per_frame > 0:
            raise ValueError(f"the frame time limit must be positive, not {seconds_per_frame}")
        self.seconds_per_frame = float(seconds_per_frame)
        self._runs: dict[int, Watch] = {}
        self._ids = itertools.count()
        self._changed = threading.Condition()
        self._closed = False
        self.stuck: Watch | None = None  # the first run that ignored terminate
        self._thread = threading.Thread(target=self._watch, name="siwnet-frame-timeout", daemon=True)
        self._thread.start()

    @contextlib.contextmanager
    def run(self, frames: int) -> Iterator[Watch]:
        """A Watch (its .options go to session.run) for one model run on `frames` frames."""
        watch = Watch(ort.RunOptions(), self.seconds_per_frame * frames)
        key = next(self._ids)
        with self._changed:
            self._runs[key] = watch
            self._changed.notify()
        try:
            yield watch
        finally:
            with self._changed:
                del self._runs[key]

    def close(self) -> None:
        with self._changed:
            self._closed = True
            self._changed.notify()
        self._thread.join(timeout=1.0)

    def _watch(self) -> None:
        with self._changed:
            while not self._closed:
                now = time.monotonic()
                wake = now + 3600.0
                for watch in self._runs.values():
                    if not watch.terminated and now >= watch.deadline:
                        watch.options.terminate = True
                        watch.terminated = True
                    if watch.terminated and self.stuck is None and now >= watch.deadline + STUCK_GRACE_SECONDS:
                        self.stuck = watch
                    if not watch.terminated:
                        wake = min(wake, watch.deadline)
                    elif self.stuck is None:
                        wake = min(wake, watch.deadline + STUCK_GRACE_SECONDS)
                self._changed.wait(timeout=max(wake - now, 0.001))


class Watch:
    """One watched model run."""

    def __init__(self, options: ort.RunOptions, limit: float):
        self.options = options
        self.limit = limit
        self.deadline = time.monotonic() + limit
        self.terminated = False  # set by the watchdog when the run went over its limit
