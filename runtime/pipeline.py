"""The folder pipeline: frames decoded and warped on a thread pool while the model runs.

Results come out in input order. At most `workers + 2 * batch_size` frames are in
flight at any time, so memory stays flat however long the list of inputs is.
OpenCV's decode and warp and onnxruntime's kernels release the GIL, so the decode
threads and the model share the cores for real.
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from siwnet.runtime import frames
from siwnet.runtime.estimator import Estimate, FrictionEstimator


@dataclass
class FrameResult:
    image: str  # the input's name in the output
    path: Path
    estimate: Estimate | None = None
    error: str | None = None
    prepare_seconds: float = 0.0  # read + decode + warp, on a worker thread
    infer_seconds: float = 0.0  # this frame's share of its batch's model run
    frame: np.ndarray | None = None  # kept only when asked for (rendering)
    bev: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.estimate is not None


@dataclass
class _Prepared:
    bev: np.ndarray | None
    frame: np.ndarray | None
    error: str | None
    seconds: float


def _prepare(estimator: FrictionEstimator, path: Path, keep_frame: bool) -> _Prepared:
    start = time.perf_counter()
    try:
        frame = estimator.decode(frames.read_frame_bytes(path))
        bev = estimator.warp(frame)
    except ValueError as error:  # FrameError, FrameSizeError: the reason is for the user
        return _Prepared(None, None, str(error), time.perf_counter() - start)
    except Exception as error:  # an unexpected decoder failure must not stop the run
        return _Prepared(None, None, f"could not read the frame ({type(error).__name__}: {error})",
                         time.perf_counter() - start)
    return _Prepared(bev, frame if keep_frame else None, None, time.perf_counter() - start)


def run_pipeline(estimator: FrictionEstimator, inputs: Iterable[tuple[str, Path]], batch_size: int = 1,
                 workers: int = 2, keep_frames: bool = False) -> Iterator[FrameResult]:
    """Yield one FrameResult per (name, path) input, in input order."""
    if batch_size < 1 or workers < 1:
        raise ValueError("batch_size and workers must be at least 1")
    inputs = iter(inputs)
    window: deque[tuple[str, Path, Future]] = deque()
    limit = workers + 2 * batch_size
    pending: list[tuple[str, Path, _Prepared]] = []
    executor = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="siwnet-decode")
    try:
        while True:
            while len(window) < limit:
                item = next(inputs, None)
                if item is None:
                    break
                name, path = item
                window.append((name, path, executor.submit(_prepare, estimator, Path(path), keep_frames)))
            if not window:
                break
            name, path, future = window.popleft()
            prepared = future.result()
            if prepared.error is not None:
                # Rows keep input order: frames waiting for a batch go out first.
                yield from _run_batch(estimator, pending)
                pending = []
                yield FrameResult(name, Path(path), error=prepared.error, prepare_seconds=prepared.seconds)
                continue
            pending.append((name, Path(path), prepared))
            if len(pending) == batch_size:
                yield from _run_batch(estimator, pending)
                pending = []
        yield from _run_batch(estimator, pending)
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


def _run_batch(estimator: FrictionEstimator, batch: list) -> Iterator[FrameResult]:
    if not batch:
        return
    start = time.perf_counter()
    try:
        estimates = estimator.estimate_bevs(np.stack([prepared.bev for _, _, prepared in batch]))
        failure = None
    except Exception as error:  # e.g. out of memory: these frames fail, the run goes on
        estimates, failure = None, f"inference failed ({type(error).__name__}: {error})"
    share = (time.perf_counter() - start) / len(batch)
    for index, (name, path, prepared) in enumerate(batch):
        result = FrameResult(name, path, prepare_seconds=prepared.seconds, infer_seconds=share,
                             frame=prepared.frame, bev=prepared.bev if prepared.frame is not None else None)
        if failure is not None:
            result.error = failure
        else:
            estimate = estimates[index]
            if estimate.valid:
                result.estimate = estimate
            else:
                result.error = "the model returned a non-finite value (NaN or inf); this result cannot be used"
        yield result
