"""Which onnxruntime session settings and pipeline shapes suit a 2-core board.

    python benchmarks/session_settings.py --model M [--calib C] [--rounds 5]

Pinned to 2 cores. Two tables, each configuration measured in turn within every
round (so load changes on the machine hit all of them), medians over the rounds:
  1. the bare model, batch 1: ms per frame for intra-op threads, inter-op threads with
     parallel execution, thread spinning and the memory arena;
  2. the folder pipeline (worker threads each running whole frames): frames per second
     for workers, intra-op threads per model run, spinning and batch size.
Each line also gives the CPU milliseconds per frame of the whole process: on a machine
shared with other work, that shows the cost of a setting (spinning burns CPU) even when
the wall-clock figures are disturbed.
Each configuration gets its own session, and only one session exists at a time.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from infer_throughput import make_frames

from siwnet.batch.pipeline import run_pipeline
from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import DEFAULT_MODEL
from siwnet.profiler.pinned_workers import pin_cores
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.session import SessionSettings

SESSION_CASES = {
    "defaults (2 threads, sequential, no spinning, arena)": SessionSettings(),
    "1 intra-op thread": SessionSettings(intra_op_threads=1),
    "spinning on": SessionSettings(spinning=True),
    "parallel execution, 2 inter-op threads": SessionSettings(sequential=False, inter_op_threads=2),
    "memory arena off": SessionSettings(memory_arena=False),
}
# (label, settings, workers, batch): each worker runs whole frames (read, decode, warp, model).
PIPELINE_CASES = [
    ("siwnet-infer defaults: 2 workers x 1 thread, batch 1", SessionSettings(intra_op_threads=1), 2, 1),
    ("1 worker x 2 threads", SessionSettings(), 1, 1),
    ("1 worker x 2 threads, spinning on", SessionSettings(spinning=True), 1, 1),
    ("2 workers x 2 threads", SessionSettings(), 2, 1),
    ("3 workers x 1 thread", SessionSettings(intra_op_threads=1), 3, 1),
    ("2 workers x 1 thread, batch 2", SessionSettings(intra_op_threads=1), 2, 2),
    ("2 workers x 1 thread, batch 4", SessionSettings(intra_op_threads=1), 2, 4),
]


def model_ms(model: Path, calibration, settings: SessionSettings, frames: int) -> tuple[float, float]:
    """Median wall ms per frame, and CPU ms per frame of the whole process (all threads)."""
    estimator = FrictionEstimator(model, calibration, settings=settings)
    bev = np.random.default_rng(0).integers(0, 256, (1, 324, 324, 3), dtype=np.uint8)
    for _ in range(3):
        estimator.estimate_bevs(bev)
    times = []
    cpu_start = time.process_time()
    for _ in range(frames):
        start = time.perf_counter()
        estimator.estimate_bevs(bev)
        times.append(time.perf_counter() - start)
    cpu = (time.process_time() - cpu_start) / frames
    del estimator
    gc.collect()
    return statistics.median(times) * 1000, cpu * 1000


def pipeline_fps(
    model: Path, calibration, settings, workers: int, batch: int, paths: list[Path]
) -> tuple[float, float]:
    """Frames per second, and CPU ms per frame of the whole process (all threads)."""
    estimator = FrictionEstimator(model, calibration, settings=settings)
    estimator.estimate_file(paths[0])
    inputs = [(p.name, p) for p in paths]
    start, cpu_start = time.perf_counter(), time.process_time()
    count = sum(1 for _ in run_pipeline(estimator, inputs, batch_size=batch, workers=workers))
    fps = count / (time.perf_counter() - start)
    cpu = (time.process_time() - cpu_start) / count
    del estimator
    gc.collect()
    return fps, cpu * 1000


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path(DEFAULT_MODEL))
    parser.add_argument("--calib", type=Path, default=Path(DEFAULT_CAMERA))
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--frames", type=int, default=40, help="frames per measurement (default 40)")
    args = parser.parse_args()
    cores = pin_cores(2)
    calibration = load_calibration(args.calib)

    session_ms = {name: [] for name in SESSION_CASES}
    fps = {case[0]: [] for case in PIPELINE_CASES}
    with tempfile.TemporaryDirectory(prefix="siwnet-settings-") as scratch:
        paths = make_frames(Path(scratch), calibration, args.frames)
        for _ in range(args.rounds):
            for name, settings in SESSION_CASES.items():
                session_ms[name].append(model_ms(args.model, calibration, settings, args.frames))
            for label, settings, workers, batch in PIPELINE_CASES:
                fps[label].append(pipeline_fps(args.model, calibration, settings, workers, batch, paths))

    print(
        f"pinned to cores {cores}, {args.rounds} rounds, medians "
        f"({calibration.image_width}x{calibration.image_height} JPEG frames)"
    )
    print(f"load average {os.getloadavg()[0]:.1f} at the end (wall-clock figures move with it; CPU ms do not)")
    print(f"\n  {'bare model, batch 1':<56} {'ms/frame':>9} {'CPU ms':>8}")
    for name, values in session_ms.items():
        wall, cpu = (statistics.median(v) for v in zip(*values))
        print(f"  {name:<56} {wall:9.2f} {cpu:8.2f}")
    print(f"\n  {'folder pipeline':<56} {'frames/s':>9} {'CPU ms':>8}")
    for label, values in fps.items():
        rate, cpu = (statistics.median(v) for v in zip(*values))
        print(f"  {label:<56} {rate:9.1f} {cpu:8.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
