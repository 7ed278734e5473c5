"""Fixtures for siwnet-stream: the MJPEG camera stand-in, small JPEG frames, an estimator, a run in a thread."""

from __future__ import annotations

import importlib.util
import json
import threading
import time

import cv2
import pytest

from siwnet.models import DEFAULT_INT8_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.session import SessionSettings
from siwnet.stream.capture import Backoff
from siwnet.stream.health import HealthPolicy
from siwnet.stream.loop import StreamOptions, run_stream


@pytest.fixture(scope="session")
def mjpeg_server(repo_root):
    """The MjpegServer class of benchmarks/mjpeg_server.py (the benchmark serves with the same code)."""
    spec = importlib.util.spec_from_file_location("mjpeg_server", repo_root / "benchmarks" / "mjpeg_server.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def small_jpegs(textured_frame):
    """Eight 480x288 JPEG frames of small_camera_path's camera, as bytes."""
    return [cv2.imencode(".jpg", textured_frame(40 + i), [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes() for i in range(8)]


@pytest.fixture(scope="session")
def small_estimator(small_camera_path):
    """The bundled int8 model with the small test camera, on one thread (tests run side by side)."""
    return FrictionEstimator(DEFAULT_INT8_MODEL, small_camera_path, settings=SessionSettings(intra_op_threads=1))


class RecordList:
    """An output that keeps each record as the dict its JSON line reads back to."""

    def __init__(self):
        self.records: list[dict] = []

    def send(self, record) -> None:
        line = record.json_line()
        assert line.endswith("\n") and line.count("\n") == 1
        self.records.append(json.loads(line))

    def close(self) -> None:
        pass


class StreamRun:
    """run_stream on a thread: records arrive in .output.records; stop() ends it and gives the summary."""

    def __init__(self, estimator, source, outputs=(), **options):
        self.output = RecordList()
        self.stop_event = threading.Event()
        options.setdefault("backoff", Backoff(0.05, 0.3))
        options.setdefault("policy", HealthPolicy(max_frame_age_s=5.0, stale_after_s=0.5))
        self._outcome = {}
        self._thread = threading.Thread(
            target=self._run, args=(estimator, source, [self.output, *outputs], StreamOptions(**options)), daemon=True
        )
        self._thread.start()

    def _run(self, estimator, source, outputs, options):
        self._outcome["summary"] = run_stream(estimator, source, outputs, options, self.stop_event)

    @property
    def records(self) -> list[dict]:
        return self.output.records

    def wait_for(self, condition, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while not condition(self.records):
            assert time.monotonic() < deadline, f"timed out; records so far: {self.records[-3:]}"
            time.sleep(0.02)

    def stop(self, timeout: float = 20.0):
        self.stop_event.set()
        return self.join(timeout)

    def join(self, timeout: float = 20.0):
        self._thread.join(timeout)
        assert not self._thread.is_alive(), "the stream did not stop"
        return self._outcome["summary"]


@pytest.fixture
def stream_run():
    """stream_run(estimator, source, outputs=(), **StreamOptions fields) -> a StreamRun, stopped at teardown."""
    runs = []

    def start(*args, **kwargs) -> StreamRun:
        run = StreamRun(*args, **kwargs)
        runs.append(run)
        return run

    yield start
    for run in runs:
        run.stop_event.set()
