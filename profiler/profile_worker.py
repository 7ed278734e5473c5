"""One model's measured loop for `siwnet profile`, run in its own process.

Each model gets a worker process (see pinned_workers.py); the parent tells one at a time
to run a block of frames (`run N` on stdin) and reads back one JSON line of per-stage
times in milliseconds; `trace` ends onnxruntime's profiling and answers its trace file.
With "raw" in the config the frames are decoded once, before timing, and the loop times
what a camera driver's BGR arrays go through: frame checks, warp and inference, no read, no decode.

    python -m siwnet.profiler.profile_worker '{"model": ..., "calib": ..., "images": [...], ...}'
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from siwnet.profiler.pinned_workers import reply, serve
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.frames import read_frame_bytes
from siwnet.runtime.session import SessionSettings

STAGES = ("read", "decode", "checks", "warp", "inference", "frame")
RAW_STAGES = ("checks", "warp", "inference", "frame")  # checks: the road view only (no JPEG bytes)
# Decoded frames held in memory for --raw (a 1920x1024 BGR frame is 5.9 MB).
RAW_FRAMES = 16


def measure(
    estimator, images: list[str | Path], count: int, start_index: int, clock=time.perf_counter
) -> dict[str, list[float]]:
    """Milliseconds per stage for `count` frames, one after another, from images[start_index] on."""
    times = {stage: [] for stage in STAGES}
    # One frame buffer for the loop, as each worker thread of siwnet-infer has: the decode
    # stage then times the decode, not the fresh memory a new frame array would touch.
    shape = getattr(estimator, "decode_shape", None)
    out = np.empty(shape, np.uint8) if shape else None
    for index in range(start_index, start_index + count):
        t0 = clock()
        data = read_frame_bytes(images[index % len(images)])
        t1 = clock()
        frame = estimator.decode(data, out=out) if out is not None else estimator.decode(data)
        t2 = clock()
        estimator.check(frame, data)
        t3 = clock()
        bev = estimator.warp(frame)
        t4 = clock()
        estimator.estimate_bevs(bev[None])
        t5 = clock()
        for stage, seconds in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t5 - t0)):
            times[stage].append(seconds * 1000.0)
    return times


def measure_raw(
    estimator, frames: list[np.ndarray], count: int, start_index: int, clock=time.perf_counter
) -> dict[str, list[float]]:
    """Milliseconds per stage for `count` BGR frames already in memory: checks, warp, inference, all."""
    times = {stage: [] for stage in RAW_STAGES}
    for index in range(start_index, start_index + count):
        t0 = clock()
        frame = estimator.check(frames[index % len(frames)])
        t1 = clock()
        bev = estimator.warp(frame)
        t2 = clock()
        estimator.estimate_bevs(bev[None])
        t3 = clock()
        for stage, seconds in zip(RAW_STAGES, (t1 - t0, t2 - t1, t3 - t2, t3 - t0)):
            times[stage].append(seconds * 1000.0)
    return times


def main(config_text: str) -> int:
    config = json.loads(config_text)
    raw = bool(config.get("raw"))
    try:
        settings = SessionSettings(intra_op_threads=config["threads"], profile_prefix=config.get("ort_profile_prefix"))
        # A camera driver hands over full-size frames: no reduced decode to profit from.
        estimator = FrictionEstimator(
            config["model"],
            config["calib"],
            provider=config["provider"],
            settings=settings,
            decode="full" if raw else config["decode"],
            self_test=config["self_test"],
        )
        if raw:
            frames = [estimator.decode(read_frame_bytes(path)) for path in config["images"][:RAW_FRAMES]]
            measure_raw(estimator, frames, len(frames), 0)
        else:
            measure(estimator, config["images"], len(config["images"]), 0)  # every frame must be usable
    except ValueError as error:  # contract, calibration, provider and frame errors: one line each
        reply({"error": str(error)})
        return 2
    ready = {
        "ready": True,
        "quantization": estimator.contract.quantization,
        "reduction": estimator.reduction,
        "providers": estimator.session.get_providers(),
        "stages": list(RAW_STAGES if raw else STAGES),
    }
    if raw:
        ready["raw_frames"] = {"count": len(frames), "shape": list(frames[0].shape)}
    reply(ready)
    done = 0

    def run(count: str) -> dict:
        nonlocal done
        if raw:
            times = measure_raw(estimator, frames, int(count), done)
        else:
            times = measure(estimator, config["images"], int(count), done)
        done += int(count)
        return {"times": times}

    def trace() -> dict:
        return {"ort_profile": estimator.session.end_profiling() if config.get("ort_profile_prefix") else None}

    serve({"run": run, "trace": trace})
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
