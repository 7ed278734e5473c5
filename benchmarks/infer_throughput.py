"""Throughput of siwnet-infer on a folder of camera frames, against its two-core bound.

    python benchmarks/infer_throughput.py [--frames DIR] [--model M] [--calib C] [--repeats 3]

Measures in one run, pinned to 2 cores, on the same folder of JPEG frames:
  (a) frames per second of `siwnet-infer` on the folder (its own summary, model load excluded);
  (b) a plain sequential loop with the same model: read, decode, warp, infer, frame after frame;
  (c) single-thread milliseconds per frame of decoding (d), warping (w) and inference (i).
The two-core bound is 2 / (d + w + i): both cores busy with useful work all the time.
For reference it also measures (e): two independent single-thread sequential loops, one
per core, each in its own process, at the same time. Nothing is shared between them but
the machine, so (e) shows how far two busy cores fall short of twice one busy core here
(shared caches and memory, clock speed), a loss no pipeline can win back.
On a machine shared with other work, wall-clock figures move with the load; the CPU time
per frame of siwnet-infer against that of the bare stages does not, and shows how much
work the pipeline adds.
Each figure is the median of --repeats runs, taken in turn. Without --frames, 1920x1024
textured JPEG frames are made for the calibrated camera.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import DEFAULT_MODEL
from siwnet.profiler.pinned_workers import CoreChoiceError, pin_cores
from siwnet.profiler.profile_worker import measure
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.session import SessionSettings

REPO = Path(__file__).resolve().parent.parent


def make_frames(folder: Path, calibration, count: int) -> list[Path]:
    """Smooth colour texture with sensor noise: about as costly to decode as a road frame."""
    width, height = calibration.image_size
    rng = np.random.default_rng(0)
    paths = []
    for index in range(count):
        coarse = rng.integers(0, 256, (height // 16, width // 16, 3), dtype=np.uint8)
        image = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
        image = np.clip(image + rng.normal(0, 6, image.shape), 0, 255).astype(np.uint8)
        path = folder / f"frame_{index:04d}.jpg"
        cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        paths.append(path)
    return paths


def single_thread_stages(model: Path, calibration, paths: list[Path], clock=time.perf_counter) -> dict[str, float]:
    """Median single-thread ms per frame of decode, warp and inference (file reads not counted).

    clock=time.thread_time gives CPU time instead of wall time: everything runs on this
    thread (one intra-op thread runs on the caller), so other load on the machine does
    not count.
    """
    cv2.setNumThreads(1)
    estimator = FrictionEstimator(model, calibration, settings=SessionSettings(intra_op_threads=1))
    measure(estimator, paths, 1, 0)  # warm-up
    times = measure(estimator, paths, len(paths), 0, clock)
    cv2.setNumThreads(-1)
    return {
        name: statistics.median(times[stage]) for name, stage in (("d", "decode"), ("w", "warp"), ("i", "inference"))
    }


def sequential_loop_fps(model: Path, calibration, paths: list[Path]) -> float:
    """(b): one frame after another, the model on its default two threads."""
    estimator = FrictionEstimator(model, calibration)
    estimator.estimate_file(paths[0])  # warm-up
    start = time.perf_counter()
    for path in paths:
        estimator.estimate_file(path)
    return len(paths) / (time.perf_counter() - start)


def _solo_loop(model: Path, calibration, paths: list[Path], core: int, start, queue) -> None:
    pin_cores([core])
    estimator = FrictionEstimator(model, calibration, settings=SessionSettings(intra_op_threads=1))
    estimator.estimate_file(paths[0])  # warm-up
    start.wait()
    began = time.perf_counter()
    for path in paths:
        estimator.estimate_file(path)
    queue.put(time.perf_counter() - began)


def two_solo_loops_fps(model: Path, calibration, paths: list[Path], cores: list[int]) -> float:
    """(e): frames per second of two single-thread sequential loops in two processes, one per core."""
    context = multiprocessing.get_context("spawn")  # no onnxruntime threads inherited
    start, queue = context.Barrier(len(cores)), context.Queue()
    workers = [
        context.Process(target=_solo_loop, args=(model, calibration, paths, core, start, queue)) for core in cores
    ]
    for worker in workers:
        worker.start()
    elapsed = [queue.get() for _ in workers]
    for worker in workers:
        worker.join()
    return len(cores) * len(paths) / max(elapsed)


def siwnet_infer_fps(model: Path, calib: Path, inputs: list[Path], extra: list[str]) -> tuple[float, float]:
    """(a): the command itself on the frames: frames/s from its summary line, and the CPU
    seconds it used in all (all threads, model load included)."""
    with tempfile.TemporaryDirectory() as scratch:
        command = [
            sys.executable,
            "-m",
            "siwnet.commands.infer",
            *map(str, inputs),
            "--model",
            str(model),
            "--calib",
            str(calib),
            "-o",
            str(Path(scratch) / "results.csv"),
            "--no-progress",
            *extra,
        ]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        result = subprocess.run(command, capture_output=True, text=True, check=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    match = re.search(r"([0-9.]+) frames/s", result.stderr)
    if match is None:
        raise RuntimeError(f"no frames/s in the summary: {result.stderr!r}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return float(match.group(1)), cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=Path, help="folder of JPEG frames of the camera (default: made here)")
    parser.add_argument("--count", type=int, default=120, help="frames to make without --frames (default 120)")
    parser.add_argument("--model", type=Path, default=Path(DEFAULT_MODEL))
    parser.add_argument(
        "--calib", type=Path, default=None, help="default: examples/camera.yaml, else the bundled camera"
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--infer-args", default="", help="extra siwnet-infer options, e.g. '--batch 2 --workers 2'")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()

    calib = args.calib or (
        REPO / "examples" / "camera.yaml" if (REPO / "examples" / "camera.yaml").is_file() else Path(DEFAULT_CAMERA)
    )
    if not args.model.is_file():
        print(f"model {args.model} not found: give one with --model", file=sys.stderr)
        return 2
    try:
        cores = pin_cores(2)  # this process and the siwnet-infer it starts
    except CoreChoiceError:
        print("needs two cores", file=sys.stderr)
        return 2
    calibration = load_calibration(calib)

    with tempfile.TemporaryDirectory(prefix="siwnet-bench-") as scratch:
        folder = args.frames or Path(scratch)
        paths = (
            sorted(p for p in folder.iterdir() if p.suffix.lower() in (".jpg", ".jpeg"))
            if args.frames
            else make_frames(folder, calibration, args.count)
        )
        runs = {
            "a": [],
            "b": [],
            "e": [],
            "d": [],
            "w": [],
            "i": [],
            "a_cpu_ms": [],
            "d_cpu": [],
            "w_cpu": [],
            "i_cpu": [],
        }
        extra = args.infer_args.split()
        for _ in range(args.repeats):
            fps, cpu_all = siwnet_infer_fps(args.model, calib, [folder], extra)
            _, cpu_one = siwnet_infer_fps(args.model, calib, paths[:1], extra)  # start-up and model load
            runs["a"].append(fps)
            runs["a_cpu_ms"].append((cpu_all - cpu_one) * 1000 / (len(paths) - 1))
            runs["b"].append(sequential_loop_fps(args.model, calibration, paths))
            runs["e"].append(two_solo_loops_fps(args.model, calibration, paths, cores))
            for name, value in single_thread_stages(args.model, calibration, paths).items():
                runs[name].append(value)
            for name, value in single_thread_stages(args.model, calibration, paths, time.thread_time).items():
                runs[f"{name}_cpu"].append(value)

    figures = {name: statistics.median(values) for name, values in runs.items()}
    bound = 2000.0 / (figures["d"] + figures["w"] + figures["i"])
    # CPU time per frame does not depend on other load: siwnet-infer's overhead over the
    # bare stages (thread hand-over, spinning, contention) shows as a ratio below 1.
    cpu_stages = figures["d_cpu"] + figures["w_cpu"] + figures["i_cpu"]
    report = {
        "machine": f"{os.uname().machine}, {os.cpu_count()} cores visible, pinned to {cores}",
        "frames": f"{len(paths)} x {calibration.image_width}x{calibration.image_height} JPEG",
        "model": str(args.model),
        "repeats": args.repeats,
        "runs": runs,
        "a_siwnet_infer_fps": figures["a"],
        "b_sequential_fps": figures["b"],
        "d_ms": figures["d"],
        "w_ms": figures["w"],
        "i_ms": figures["i"],
        "two_core_bound_fps": bound,
        "a_over_bound": figures["a"] / bound,
        "a_over_b": figures["a"] / figures["b"],
        "e_two_solo_loops_fps": figures["e"],
        "e_over_bound": figures["e"] / bound,
        "a_over_e": figures["a"] / figures["e"],
        "a_cpu_ms_per_frame": figures["a_cpu_ms"],
        "stages_cpu_ms": cpu_stages,
        "d_cpu_ms": figures["d_cpu"],
        "w_cpu_ms": figures["w_cpu"],
        "i_cpu_ms": figures["i_cpu"],
        "cpu_efficiency": cpu_stages / figures["a_cpu_ms"],
        "load_average": os.getloadavg(),
    }
    print(f"{report['frames']}, {report['machine']}, medians of {args.repeats}")
    print(
        f"(c) single thread: decode {figures['d']:.2f} ms, warp {figures['w']:.2f} ms, inference {figures['i']:.2f} ms"
        f"  -> two-core bound {bound:.1f} frames/s"
    )
    print(f"(a) siwnet-infer       {figures['a']:6.1f} frames/s  ({report['a_over_bound']:.0%} of the bound)")
    print(f"(b) sequential loop    {figures['b']:6.1f} frames/s  (a/b = {report['a_over_b']:.2f})")
    print(
        f"(e) two solo loops     {figures['e']:6.1f} frames/s  ({report['e_over_bound']:.0%} of the bound: "
        f"the machine's own two-core ceiling; a/e = {report['a_over_e']:.2f})"
    )
    print(
        f"CPU time per frame: siwnet-infer {figures['a_cpu_ms']:.2f} ms, bare stages d+w+i {cpu_stages:.2f} ms "
        f"(d {figures['d_cpu']:.2f}, w {figures['w_cpu']:.2f}, i {figures['i_cpu']:.2f}) "
        f"(efficiency {report['cpu_efficiency']:.0%}); load average {os.getloadavg()[0]:.1f}"
    )
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
