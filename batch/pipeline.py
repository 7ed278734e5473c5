"""The folder pipeline: whole frames on a pool of worker threads, results in input order.

Each worker reads, decodes and warps its frames and runs the model on them, all on its
own thread. With one onnxruntime intra-op thread per model run, two workers keep two
cores busy with useful work and nothing is handed from thread to thread: OpenCV's
decode and warp and onnxruntime's Run release the GIL, and one session may run on
several threads at once. (Decode threads feeding a multi-threaded model would make two
thread pools compete for the same cores; benchmarks/README.md has the figures.)
At most 2 * workers tasks of `batch_size` frames are in flight at any time, so memory
stays flat however long the list of inputs is.
"""

from __future__ import annotations

import contextlib
import itertools
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from siwnet.batch.frame_timeout import FrameTimeout, StuckModelError
from siwnet.model_contract import ModelOutputError
from siwnet.runtime import frames
from siwnet.runtime.estimate import Estimate
from siwnet.runtime.estimator import FrictionEstimator


@dataclass
class FrameResult:
    name: str  # the input's name in the output
    path: Path
    estimate: Estimate | None = None
    error: str | None = None
    prepare_seconds: float = 0.0  # read + decode + frame checks + warp
    infer_seconds: float = 0.0  # this frame's share of its batch's model run
    frame: np.ndarray | None = None  # kept only when asked for (rendering)
    bev: np.ndarray | None = None
    picture_scale: float = 1.0  # the sigma scale of the frame's picture-quality band (siwnet.picture_quality)

    @property
    def ok(self) -> bool:
        return self.estimate is not None


def run_pipeline(
    estimator: FrictionEstimator,
    inputs: Iterable[tuple[str, Path]],
    batch_size: int = 1,
    workers: int = 2,
    keep_frames: bool = False,
    frame_timeout: FrameTimeout | None = None,
    read: Callable[[Any], bytes | np.ndarray] = frames.read_frame_bytes,
) -> Iterator[FrameResult]:
    """Yield one FrameResult per (name, path) input, in input order.

    read(source) gives a frame's file bytes, or a decoded BGR frame for sources that carry
    raw pixels (a bag's Image messages); FrameError with the reason when it cannot.

    Inputs are taken `batch_size` at a time; a worker prepares those frames and runs
    the model once on the ones that could be read. With frame_timeout, a model run over
    its limit is stopped and its frames get error rows; StuckModelError when a run ignores
    the stop (the session is lost: nothing more can run on it).
    """
    if batch_size < 1 or workers < 1:
        raise ValueError("batch_size and workers must be at least 1")
    tasks = _take(iter(inputs), batch_size)
    window: deque[Future[list[FrameResult]]] = deque()
    executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="siwnet-frame")
    try:
        while True:
            # Two tasks per worker: one running, one ready, so a worker never waits for the main thread.
            while len(window) < 2 * workers:
                task = next(tasks, None)
                if task is None:
                    break
                window.append(
                    executor.submit(run_task, estimator, task, keep_frames, read=read, frame_timeout=frame_timeout)
                )
            if not window:
                break
            yield from _wait(window.popleft(), frame_timeout)
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


def _wait(task: Future[list[FrameResult]], frame_timeout: FrameTimeout | None) -> list[FrameResult]:
    while True:
        try:
            return task.result(timeout=None if frame_timeout is None else 0.5)
        except FutureTimeout:  # only with a frame_timeout
            if frame_timeout is not None and frame_timeout.stuck is not None:
                raise StuckModelError(
                    f"a model run went on past its time limit ({frame_timeout.stuck.limit:g} s) and could not be "
                    "stopped; the model cannot run any more frames in this process"
                ) from None


def _take(inputs: Iterator[tuple[str, Any]], size: int) -> Iterator[list[tuple[str, Any]]]:
    while chunk := list(itertools.islice(inputs, size)):
        yield chunk


def run_task(
    estimator: FrictionEstimator,
    task: list[tuple[str, Path]],
    keep_frames: bool = False,
    read: Callable[[Any], bytes | np.ndarray] = frames.read_frame_bytes,
    frame_timeout: FrameTimeout | None = None,
) -> list[FrameResult]:
    """One FrameResult per (name, source): `read(source)` gives the frame's bytes (FrameError with the
    reason when it cannot), then decode, warp and one model run for the frames that could be read."""
    results = [FrameResult(name, Path(source)) for name, source in task]
    ready, bevs = [], []
    for result, (_, source) in zip(results, task):
        start = time.perf_counter()
        bev = _prepare(estimator, result, keep_frames, read, source)
        result.prepare_seconds = time.perf_counter() - start
        if bev is not None:
            ready.append(result)
            bevs.append(bev)
    if ready:
        _estimate(estimator, ready, np.stack(bevs), frame_timeout)
    return results


_thread_buffers = threading.local()


def _decode_buffer(estimator: FrictionEstimator) -> np.ndarray | None:
    """This worker thread's frame buffer: each frame is warped before the next is decoded into it."""
    shape = estimator.decode_shape
    if shape is None:
        return None
    buffer = getattr(_thread_buffers, "frame", None)
    if buffer is None or buffer.shape != shape:
        buffer = _thread_buffers.frame = np.empty(shape, np.uint8)
    return buffer


def _prepare(
    estimator: FrictionEstimator,
    result: FrameResult,
    keep_frame: bool,
    read: Callable[[Any], bytes | np.ndarray] = frames.read_frame_bytes,
    source: Any = None,
) -> np.ndarray | None:
    """The frame's BEV, or None with result.error saying why it could not be made."""
    try:
        # A kept frame (for rendering) must not be overwritten by the next one: no shared buffer then.
        out = None if keep_frame else _decode_buffer(estimator)
        data = read(result.path if source is None else source)
        if isinstance(data, np.ndarray):  # a raw image message of a bag comes decoded
            frame, result.picture_scale = estimator.check_frame(data, None)
        else:
            frame, result.picture_scale = estimator.check_frame(estimator.decode(data, out=out), data)
        bev = estimator.warp(frame)
    except ValueError as error:  # FrameError: the reason is for the user
        result.error = str(error)
        return None
    except Exception as error:  # an unexpected decoder failure must not stop the run
        result.error = f"could not read the frame ({type(error).__name__}: {error})"
        return None
    if keep_frame:
        result.frame, result.bev = frame, bev
    return bev


def _estimate(
    estimator: FrictionEstimator, batch: list[FrameResult], bevs: np.ndarray, frame_timeout: FrameTimeout | None = None
) -> None:
    start = time.perf_counter()
    watching = frame_timeout.run(len(batch)) if frame_timeout is not None else contextlib.nullcontext()
    with watching as watch:
        try:
            estimates = estimator.estimate_bevs(
                bevs, None if watch is None else watch.options, [result.picture_scale for result in batch]
            )
        except ModelOutputError as error:  # outputs that cannot be matched to the frames
            for result in batch:
                result.error = str(error)
            return
        except Exception as error:  # e.g. out of memory: these frames fail, the run goes on
            if frame_timeout is not None and watch is not None and watch.terminated:
                reason = (
                    f"the model did not finish within the time limit ({frame_timeout.seconds_per_frame:g} s "
                    f"per frame) and was stopped"
                )
            else:
                reason = f"inference failed ({type(error).__name__}: {error})"
            for result in batch:
                result.error = reason
            return
    share = (time.perf_counter() - start) / len(batch)
    for index, result in enumerate(batch):
        result.infer_seconds = share
        estimate = estimates[index]
        result.error = estimate.problem
        if result.error is None:
            result.estimate = estimate
