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

import itertools
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from siwnet.model_contract import ModelOutputError
from siwnet.runtime import frames
from siwnet.runtime.estimator import Estimate, FrictionEstimator


@dataclass
class FrameResult:
    name: str  # the input's name in the output
    path: Path
    estimate: Estimate | None = None
    error: str | None = None
    prepare_seconds: float = 0.0  # read + decode + warp
    infer_seconds: float = 0.0  # this frame's share of its batch's model run
    frame: np.ndarray | None = None  # kept only when asked for (rendering)
    bev: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.estimate is not None


def run_pipeline(estimator: FrictionEstimator, inputs: Iterable[tuple[str, Path]], batch_size: int = 1,
                 workers: int = 2, keep_frames: bool = False) -> Iterator[FrameResult]:
    """Yield one FrameResult per (name, path) input, in input order.

    Inputs are taken `batch_size` at a time; a worker prepares those frames and runs
    the model once on the ones that could be read.
    """
    if batch_size < 1 or workers < 1:
        raise ValueError("batch_size and workers must be at least 1")
    tasks = _take(iter(inputs), batch_size)
    window: deque[Future] = deque()
    executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="siwnet-frame")
    try:
        while True:
            # Two tasks per worker: one running, one ready, so a worker never waits for the main thread.
            while len(window) < 2 * workers:
                task = next(tasks, None)
                if task is None:
                    break
                window.append(executor.submit(_run_task, estimator, task, keep_frames))
            if not window:
                break
            yield from window.popleft().result()
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


def _take(inputs: Iterator, size: int) -> Iterator[list]:
    while chunk := list(itertools.islice(inputs, size)):
        yield chunk


def _run_task(estimator: FrictionEstimator, task: list[tuple[str, Path]], keep_frames: bool) -> list[FrameResult]:
    results = [FrameResult(name, Path(path)) for name, path in task]
    ready, bevs = [], []
    for result in results:
        start = time.perf_counter()
        bev = _prepare(estimator, result, keep_frames)
        result.prepare_seconds = time.perf_counter() - start
        if bev is not None:
            ready.append(result)
            bevs.append(bev)
    if ready:
        _estimate(estimator, ready, np.stack(bevs))
    return results


def _prepare(estimator: FrictionEstimator, result: FrameResult, keep_frame: bool) -> np.ndarray | None:
    """The frame's BEV, or None with result.error saying why it could not be made."""
    try:
        frame = estimator.decode(frames.read_frame_bytes(result.path))
        bev = estimator.warp(frame)
    except ValueError as error:  # FrameError, FrameSizeError: the reason is for the user
        result.error = str(error)
        return None
    except Exception as error:  # an unexpected decoder failure must not stop the run
        result.error = f"could not read the frame ({type(error).__name__}: {error})"
        return None
    if keep_frame:
        result.frame, result.bev = frame, bev
    return bev


def _estimate(estimator: FrictionEstimator, batch: list[FrameResult], bevs: np.ndarray) -> None:
    start = time.perf_counter()
    try:
        estimates = estimator.estimate_bevs(bevs)
    except ModelOutputError as error:  # outputs that cannot be matched to the frames
        for result in batch:
            result.error = str(error)
        return
    except Exception as error:  # e.g. out of memory: these frames fail, the run goes on
        for result in batch:
            result.error = f"inference failed ({type(error).__name__}: {error})"
        return
    share = (time.perf_counter() - start) / len(batch)
    for index, result in enumerate(batch):
        result.infer_seconds = share
        estimate = estimates[index]
        result.error = estimate.problem
        if result.error is None:
            result.estimate = estimate
