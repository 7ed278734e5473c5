"""`siwnet profile`: per-stage latency of the inference path on pinned cores.

    siwnet profile --model fp32.onnx int8.onnx --calib camera.yaml --images frames/ --cores 2

Pins itself (and so its workers) to the first N allowed cores, warms up, then times
read, decode, warp, inference and the whole frame, one frame after another. Each
model runs in its own worker process; with two models the workers take turns in
short blocks, so both see the same machine state, and the ratio is printed.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

from siwnet.runtime import machine
from siwnet.runtime.profile_worker import STAGES

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
SYNTHETIC_FRAMES = 4


class ProfileRefused(Exception):
    """Keeps the profile from running: one line, exit code 2."""


def percentile(values: list[float], share: float) -> float:
    """Nearest-rank percentile (share in [0, 1]) of a non-empty list."""
    ordered = sorted(values)
    return ordered[max(0, math.ceil(share * len(ordered)) - 1)]


def summarise(times: dict[str, list[float]]) -> dict:
    stages = {
        stage: {"median_ms": percentile(values, 0.5), "p90_ms": percentile(values, 0.9),
                "p99_ms": percentile(values, 0.99), "max_ms": max(values)}
        for stage, values in times.items()
    }
    frame_mean = sum(times["frame"]) / len(times["frame"])
    return {"stages": stages, "frames_per_second": 1000.0 / frame_mean}


def pin_to_cores(cores: str) -> list[int]:
    """Pin this process (and the workers it starts) to N cores, or to the listed ones."""
    allowed = sorted(os.sched_getaffinity(0))
    try:
        if "," in cores:
            chosen = [int(part) for part in cores.split(",") if part.strip()]
        else:
            count = int(cores)
            chosen = allowed[:count] if 1 <= count <= len(allowed) else []
    except ValueError:
        chosen = []
    if not chosen or not set(chosen) <= set(allowed):
        raise ProfileRefused(f"--cores {cores}: give a count from 1 to {len(allowed)} or a list of these cores: "
                     f"{','.join(map(str, allowed))}")
    os.sched_setaffinity(0, chosen)
    return chosen


class Worker:
    """A worker process for one model (see profile_worker.py)."""

    def __init__(self, config: dict):
        self.model = config["model"]
        self.process = subprocess.Popen(
            [sys.executable, "-m", "siwnet.runtime.profile_worker", json.dumps(config)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )
        self.info = self._read()
        if "error" in self.info:
            self.close()
            raise ProfileRefused(self.info["error"])

    def _read(self) -> dict:
        line = self.process.stdout.readline()
        if not line:
            raise ProfileRefused(f"the profiling worker for {self.model} ended unexpectedly (exit code {self.process.wait()})")
        return json.loads(line)

    def run(self, count: int) -> dict[str, list[float]]:
        self.process.stdin.write(f"run {count}\n")
        self.process.stdin.flush()
        return self._read()["times"]

    def finish(self) -> str | None:
        self.process.stdin.write("quit\n")
        self.process.stdin.flush()
        trace = self._read().get("ort_profile")
        self.close()
        return trace

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                self.process.stdin.close()
                self.process.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.process.kill()
                self.process.wait()


def profile(args, scratch: Path) -> dict:
    from siwnet.cameras import DEFAULT_CAMERA
    from siwnet.models import DEFAULT_MODEL

    models = args.model or [Path(DEFAULT_MODEL)]
    if len(models) > 2:
        raise ProfileRefused(f"--model: give one or two models, not {len(models)}")
    for model in models:
        if not model.is_file():
            raise ProfileRefused(f"{model}: model file not found" + ("" if args.model else "; give one with --model"))
    calib = args.calib or Path(DEFAULT_CAMERA)
    if not calib.is_file():
        raise ProfileRefused(f"{calib}: calibration file not found")
    for name in ("runs", "warmup", "threads"):
        if getattr(args, name) < (0 if name == "warmup" else 1):
            raise ProfileRefused(f"--{name} {getattr(args, name)}: must be at least {0 if name == 'warmup' else 1}")
    cores = pin_to_cores(args.cores)
    images = _images(args.images, calib, scratch)

    workers = []
    try:
        for index, model in enumerate(models):
            prefix = None
            if args.ort_profile:
                prefix = str(scratch / f"ort-{index}")
            workers.append(Worker({"model": str(model), "calib": str(calib), "images": images, "threads": args.threads,
                                   "provider": args.provider, "decode": args.decode,
                                   "ort_profile_prefix": prefix}))
        for worker in workers:
            if args.warmup:
                worker.run(args.warmup)
        times = [{stage: [] for stage in STAGES} for _ in workers]
        # Short alternating blocks: slow drifts of the machine (clock, cache, other load) hit both.
        block = args.runs if len(workers) == 1 else max(1, min(10, args.runs // 10))
        remaining = args.runs
        while remaining > 0:
            count = min(block, remaining)
            for worker, collected in zip(workers, times):
                for stage, values in worker.run(count).items():
                    collected[stage].extend(values)
            remaining -= count
        traces = [worker.finish() for worker in workers]
    finally:
        for worker in workers:
            worker.close()

    report = {
        "machine": machine.describe(), "cores": cores, "threads": args.threads, "runs": args.runs, "warmup": args.warmup, "provider": args.provider,
        "images": str(args.images) if args.images else f"{len(images)} synthetic frames", "models": [],
    }
    for model, worker, collected, trace in zip(models, workers, times, traces):
        entry = {"model": str(model), "quantization": worker.info["quantization"],
                 "decode_reduction": worker.info["reduction"], "providers": worker.info["providers"]}
        entry.update(summarise(collected))
        if trace and args.ort_profile:
            entry["ort_profile"] = str(_save_trace(Path(trace), args.ort_profile, model, len(models)))
        report["models"].append(entry)
    if len(models) == 2:
        first, second = report["models"]
        report["ratio"] = {
            stage: first["stages"][stage]["median_ms"] / second["stages"][stage]["median_ms"]
            for stage in ("inference", "frame")
        }
    return report


def _images(folder: Path | None, calib: Path, scratch: Path) -> list[str]:
    if folder is not None:
        if not folder.is_dir():
            raise ProfileRefused(f"--images {folder}: not a folder")
        images = sorted(str(p) for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not images:
            raise ProfileRefused(f"--images {folder}: no .jpg, .jpeg or .png frames in it")
        return images
    return _synthetic_frames(calib, scratch)


def _synthetic_frames(calib: Path, scratch: Path) -> list[str]:
    """Smooth colour textures at the camera's size: they compress and decode like road frames."""
    import cv2
    import numpy as np
    from siwnet.calibration.calibration_file import CalibrationError, load_calibration

    try:
        calibration = load_calibration(calib)
    except CalibrationError as error:
        raise ProfileRefused(str(error)) from None
    width, height = calibration.image_size
    rng = np.random.default_rng(0)
    paths = []
    for index in range(SYNTHETIC_FRAMES):
        coarse = rng.integers(0, 256, (max(height // 16, 2), max(width // 16, 2), 3), dtype=np.uint8)
        image = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
        image = np.clip(image + rng.normal(0, 6, image.shape), 0, 255).astype(np.uint8)
        path = scratch / f"synthetic-{index}.jpg"
        cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        paths.append(str(path))
    return paths


def _save_trace(trace: Path, target: Path, model: Path, model_count: int) -> Path:
    if model_count > 1:
        target = target.with_name(f"{target.stem}-{model.stem}{target.suffix or '.json'}")
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(trace.read_bytes())
    return target


def format_table(report: dict) -> str:
    host = report["machine"]
    lines = [f"{host['cpu']}, {host['architecture']}, {host['cores']} cores, onnxruntime {host['onnxruntime']}",
             f"cores {','.join(map(str, report['cores']))}, {report['threads']} intra-op threads, "
             f"{report['runs']} frames per model after {report['warmup']} warm-up, frames: {report['images']}"]
    for entry in report["models"]:
        lines.append("")
        lines.append(f"{entry['model']}  (quantization {entry['quantization']}, provider {entry['providers'][0]}, "
                     f"decode 1/{entry['decode_reduction']})")
        lines.append(f"  {'stage':<10} {'median':>8} {'p90':>8} {'p99':>8} {'max':>8}   ms")
        for stage in STAGES:
            figures = entry["stages"][stage]
            lines.append(f"  {stage:<10} " + " ".join(
                f"{figures[key]:8.2f}" for key in ("median_ms", "p90_ms", "p99_ms", "max_ms")))
        lines.append(f"  {entry['frames_per_second']:.1f} frames per second, one frame after another")
        if "ort_profile" in entry:
            lines.append(f"  onnxruntime trace: {entry['ort_profile']}")
    if "ratio" in report:
        first, second = (Path(e["model"]).name for e in report["models"])
        lines.append("")
        lines.append(f"ratio {first} / {second} (medians): inference {report['ratio']['inference']:.2f}x, "
                     f"whole frame {report['ratio']['frame']:.2f}x")
    return "\n".join(lines)
