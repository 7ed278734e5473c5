"""`siwnet profile`: per-stage latency of the inference path on pinned cores.

    siwnet profile --model fp32.onnx int8.onnx --calib camera.yaml --images frames/ --cores 2

Pins itself (and so its workers) to the first N allowed cores, warms up, then times
read, decode, frame checks, warp, inference and the whole frame, one frame after another (with raw=True:
BGR frames decoded beforehand, so warp, inference and the frame only, as frames from a
camera driver). Each model runs in its own worker process; with two models the workers
take turns in short blocks, so both see the same machine state, and the ratio is printed.
The load average before and after is recorded: tail figures mean little on a busy machine.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.calibration import CalibrationError
from siwnet.calibration.reading import load_calibration
from siwnet.profiler.pinned_workers import WorkerError, WorkerProcess, alternate, pin_cores
from siwnet.runtime import machine
from siwnet.runtime.frames import IMAGE_SUFFIXES
from siwnet.runtime.jpeg_decoding import DECODER

SYNTHETIC_FRAMES = 4


class ProfileError(Exception):
    """Keeps the profile from running: one line, exit code 2."""


def percentile(values: list[float], share: float) -> float:
    """Nearest-rank percentile (share in [0, 1]) of a non-empty list."""
    ordered = sorted(values)
    return ordered[max(0, math.ceil(share * len(ordered)) - 1)]


def summarise(times: dict[str, list[float]]) -> dict:
    stages = {
        stage: {
            "median_ms": percentile(values, 0.5),
            "p90_ms": percentile(values, 0.9),
            "p99_ms": percentile(values, 0.99),
            "max_ms": max(values),
        }
        for stage, values in times.items()
    }
    frame_mean = sum(times["frame"]) / len(times["frame"])
    return {
        "stages": stages,
        "frames_per_second": 1000.0 / frame_mean,
        "frame_p99_over_median": stages["frame"]["p99_ms"] / stages["frame"]["median_ms"],
    }


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (None where the OS has none)."""
    try:
        return [round(value, 2) for value in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def profile(
    models: list[Path],
    *,
    calib: Path,
    images: Path | None,
    cores: int | list[int],
    threads: int,
    runs: int,
    warmup: int,
    provider: str,
    decode: str,
    ort_profile: Path | None,
    scratch: Path,
    raw: bool = False,
    self_test: bool = True,
) -> dict:
    """The report of one or two existing models on `cores` (a count or a list, see pin_cores).

    images: a folder of frames, or None for synthetic ones written to `scratch`; ort_profile:
    where to save onnxruntime's trace (with two models, one file each); raw: time BGR arrays
    (frame checks, warp and inference) instead of frame files (decode ignored: full-size frames).
    """
    pinned = pin_cores(cores)
    frames = _images(images, calib, scratch)
    load_before = load_average()
    workers = []
    try:
        for index, model in enumerate(models):
            config = {
                "model": str(model),
                "calib": str(calib),
                "images": frames,
                "threads": threads,
                "provider": provider,
                "decode": decode,
                "raw": raw,
                "self_test": self_test,
                "ort_profile_prefix": str(scratch / f"ort-{index}") if ort_profile else None,
            }
            workers.append(
                WorkerProcess(
                    ["-m", "siwnet.profiler.profile_worker", json.dumps(config)],
                    name=f"the profiling worker for {model}",
                )
            )
        if warmup:
            for worker in workers:
                worker.request(f"run {warmup}")
        times = [{stage: [] for stage in worker.ready["stages"]} for worker in workers]
        block = runs if len(workers) == 1 else max(1, min(10, runs // 10))
        for index, count in alternate(len(workers), runs, block):
            for stage, values in workers[index].request(f"run {count}")["times"].items():
                times[index][stage].extend(values)
        traces = [worker.request("trace")["ort_profile"] for worker in workers]
    except WorkerError as error:
        raise ProfileError(str(error)) from None
    finally:
        for worker in workers:
            worker.close()

    report = {
        "machine": machine.describe(),
        "cores": pinned,
        "threads": threads,
        "runs": runs,
        "warmup": warmup,
        "provider": provider,
        "images": str(images) if images else f"{len(frames)} synthetic frames",
        "self_test": "passed" if self_test else "skipped",
        "input": "bgr" if raw else "files",
        "load_average": {"before": load_before, "after": load_average()},
        # Decode times depend on the decoder and on how much data a frame holds: both are said.
        "jpeg_decoder": DECODER,
        "mean_frame_bytes": round(sum(Path(f).stat().st_size for f in frames) / len(frames)),
        "models": [],
    }
    for model, worker, collected, trace in zip(models, workers, times, traces):
        info = worker.ready
        entry = {"model": str(model), "quantization": info["quantization"], "providers": info["providers"]}
        if raw:
            entry["raw_frames"] = info["raw_frames"]
        else:
            entry["decode_reduction"] = info["reduction"]
        entry.update(summarise(collected))
        if trace and ort_profile:
            entry["ort_profile"] = str(_save_trace(Path(trace), ort_profile, model, len(models)))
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
            raise ProfileError(f"frames folder {folder}: not a folder")
        images = sorted(str(p) for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not images:
            raise ProfileError(
                f"frames folder {folder}: no {', '.join(IMAGE_SUFFIXES[:-1])} or {IMAGE_SUFFIXES[-1]} frames in it"
            )
        return images
    return _synthetic_frames(calib, scratch)


def _synthetic_frames(calib: Path, scratch: Path) -> list[str]:
    """Colour textures with sensor noise at the camera's size. They hold about 4 times the bytes of
    the example road frames and decode more slowly: profile with --images for the camera's own frames."""
    try:
        calibration = load_calibration(calib)
    except CalibrationError as error:
        raise ProfileError(str(error)) from None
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
    lines = [
        f"{host['cpu']}, {host['architecture']}, {host['cores']} cores, onnxruntime {host['onnxruntime']}",
        f"cores {','.join(map(str, report['cores']))}, {report['threads']} intra-op threads, "
        f"{report['runs']} frames per model after {report['warmup']} warm-up, frames: {report['images']}"
        + ("; model self-test skipped" if report.get("self_test") == "skipped" else ""),
    ]
    if report["input"] == "bgr":
        lines.append("input: BGR frames in memory, decoded beforehand (no read, no decode: a camera driver's frames)")
    else:
        lines.append(
            f"frames of {report['mean_frame_bytes'] / 1024:.0f} KiB on average, JPEG decoder {report['jpeg_decoder']}"
        )
    load = report["load_average"]
    if load["before"] and load["after"]:
        lines.append(
            f"load average (1, 5, 15 min) before {', '.join(f'{v:.2f}' for v in load['before'])}, "
            f"after {', '.join(f'{v:.2f}' for v in load['after'])}"
        )
    for entry in report["models"]:
        lines.append("")
        if "raw_frames" in entry:
            height, width = entry["raw_frames"]["shape"][:2]
            source = f"{entry['raw_frames']['count']} BGR frames {width}x{height}"
        else:
            source = f"decode 1/{entry['decode_reduction']}"
        lines.append(
            f"{entry['model']}  (quantization {entry['quantization']}, provider {entry['providers'][0]}, {source})"
        )
        lines.append(f"  {'stage':<10} {'median':>8} {'p90':>8} {'p99':>8} {'max':>8}   ms")
        for stage, figures in entry["stages"].items():
            lines.append(
                f"  {stage:<10} "
                + " ".join(f"{figures[key]:8.2f}" for key in ("median_ms", "p90_ms", "p99_ms", "max_ms"))
            )
        lines.append(
            f"  {entry['frames_per_second']:.1f} frames per second, one frame after another; "
            f"whole frame p99 / median {entry['frame_p99_over_median']:.2f}"
        )
        if "ort_profile" in entry:
            lines.append(f"  onnxruntime trace: {entry['ort_profile']}")
    if "ratio" in report:
        first, second = (Path(e["model"]).name for e in report["models"])
        lines.append("")
        lines.append(
            f"ratio {first} / {second} (medians): inference {report['ratio']['inference']:.2f}x, "
            f"whole frame {report['ratio']['frame']:.2f}x"
        )
    return "\n".join(lines)
