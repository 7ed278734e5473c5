"""The worker processes of compare_engines.py: one engine's timing loop, and the sgemm yardstick.

compare_engines.py re-runs itself with `--worker KEY` for each engine and with `--sgemm N` for the
machine's 2-core matmul rate, so that every engine has a process (and thread pools) of its own on the
pinned cores. serve_engine builds the engine, warms it up, says it is ready, and then answers the
parent's `outputs` and `run N` requests (siwnet.profiler.pinned_workers.serve); sgemm_worker prints
the GFLOP/s of N float32 matmuls as one JSON line.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from engines import THREADS, EngineSpec, make_engine

from siwnet.profiler.pinned_workers import reply, serve
from siwnet.runtime.frames import IMAGE_SUFFIXES

# The sgemm yardstick: one float32 matmul of two SGEMM_SIZE x SGEMM_SIZE matrices.
SGEMM_SIZE = 2048


def load_frames(folder: Path, calibration, count: int) -> list[np.ndarray]:
    from siwnet.runtime.frames import decode_frame, read_frame_bytes

    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)[:count]
    if not paths:
        raise ValueError(f"no {', '.join(IMAGE_SUFFIXES)} frames in {folder}")
    frames = [decode_frame(read_frame_bytes(p)) for p in paths]
    expected = (calibration.image_height, calibration.image_width)
    wrong = [p.name for p, f in zip(paths, frames) if f.shape[:2] != expected]
    if wrong:
        raise ValueError(f"frames {', '.join(wrong[:3])} are not {expected[1]}x{expected[0]}, the camera's size")
    return frames


def serve_engine(spec: EngineSpec, args) -> int:
    """The `--worker KEY` process: set up, warm up, then answer `outputs` and `run N` until the parent closes it."""
    import cv2

    cv2.setNumThreads(THREADS)
    try:
        engine, calibration = make_engine(spec, args)
        frames = load_frames(Path(args.frames), calibration, args.frame_count)
        for frame in frames[: max(1, args.warmup)]:
            engine.interval(engine.infer(engine.prepare(engine.warp(frame))))
        for _ in range(args.warmup):
            engine.infer(engine.prepare(engine.warp(frames[0])))
    except Exception as error:  # any setup failure is reported as that engine's row
        reply({"error": f"{type(error).__name__}: {str(error).splitlines()[0][:300]}"})
        return 1
    reply({"ready": True, "precision": engine.precision})
    clock = time.perf_counter
    position = 0

    def outputs() -> dict:
        """The four numbers for every frame, to compare the engines' results."""
        return {
            "outputs": [
                [
                    float(np.asarray(v).reshape(-1)[0])
                    for v in engine.interval(engine.infer(engine.prepare(engine.warp(frame))))
                ]
                for frame in frames
            ]
        }

    def run(count: str) -> dict:
        nonlocal position
        model_s, frame_s = [], []
        for _ in range(int(count)):
            frame = frames[position % len(frames)]
            position += 1
            start = clock()
            batch = engine.prepare(engine.warp(frame))
            before = clock()
            out = engine.infer(batch)
            after = clock()
            engine.interval(out)
            end = clock()
            model_s.append(after - before)
            frame_s.append(end - start)
        return {"model": model_s, "frame": frame_s}

    serve({"outputs": outputs, "run": run})
    return 0


def sgemm_worker(repeats: int) -> int:
    """The `--sgemm N` process: the GFLOP/s of N matmuls, printed as {"gflops": [...]}."""
    a = np.random.default_rng(0).standard_normal((SGEMM_SIZE, SGEMM_SIZE), dtype=np.float32)
    b = np.random.default_rng(1).standard_normal((SGEMM_SIZE, SGEMM_SIZE), dtype=np.float32)
    a @ b  # warm-up: thread pool start, page faults
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        rates.append(2 * SGEMM_SIZE**3 / (time.perf_counter() - start) / 1e9)
    print(json.dumps({"gflops": rates}), flush=True)
    return 0
