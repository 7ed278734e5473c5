"""siwnet-stream on a live 30 fps MJPEG camera stand-in: estimates/s, drops, frame age, latency, CPU, memory.

    python benchmarks/stream_bench.py [--duration 60] [--fps 30] [--frames 12] [--rate 5] [--models fp32,int8]

Synthetic frames of the bundled camera (siwnet.synth, 1920x1024 JPEG) are served as a
multipart/x-mixed-replace stream on 127.0.0.1 by benchmarks/mjpeg_server.py, in this process.
For each bundled model, each part in its own process, one after the other:
  (w) the work, frame after frame on the served JPEGs with the stream's session settings:
      decode + warp + inference, median wall ms and CPU ms per frame (all threads);
  (s) `siwnet-stream URL` free-running for --duration: estimates/s, frames dropped, frame age
      and latency p50/p99 (from its records), CPU use in cores, peak memory;
  (r) `siwnet-stream URL --rate R` for --duration: the same, and its CPU use against what its
      estimates per second of (w) cost (R per second when the machine keeps up).
CPU and memory are read from /proc with psutil (the [dev] extra) over the steady part of the
run (from 2 s after the first record); peak memory is the child's ru_maxrss. Goals:
  frame age p99 <= 1.5 x the median (w) time;   (r) CPU <= 1.2 x estimates/s x (w) CPU per frame;
  memory flat: peak RSS over the run within 10% of the peak after the first minute (runs
  shorter than two minutes compare with the peak after the first half instead, and say so).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCHMARKS))

from mjpeg_server import MjpegServer  # noqa: E402

WARM_UP_S = 2.0
MODELS = {"fp32": [], "int8": ["--int8"]}


def make_frames(folder: Path, count: int) -> list[bytes]:
    from siwnet.calibration.reading import load_calibration
    from siwnet.cameras import DEFAULT_CAMERA
    from siwnet.synth.dataset import write_dataset

    write_dataset(
        folder, count, seed=3, calibration=load_calibration(DEFAULT_CAMERA), calibration_path=DEFAULT_CAMERA, workers=1
    )
    return [path.read_bytes() for path in sorted((folder / "frames").glob("*.jpg"))]


def measure_work(model_flag: list[str], frames_dir: Path, count: int) -> dict:
    """(w) in a child process: the stream's estimator, decode + warp + inference per frame."""
    done = subprocess.run(
        [sys.executable, __file__, "_work", str(frames_dir), str(count), *model_flag],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout)


def _work_child(frames_dir: str, count: int, int8: bool) -> None:
    from siwnet.commands.model_choice import open_estimator
    from siwnet.runtime.frames import DEFAULT_MAX_PIXELS
    from siwnet.runtime.machine import usable_cores

    estimator = open_estimator(None, int8, None, "cpu", usable_cores(), "auto", DEFAULT_MAX_PIXELS)
    jpegs = [p.read_bytes() for p in sorted(Path(frames_dir, "frames").glob("*.jpg"))]
    walls, cpus = [], []
    for index in range(count + 3):
        data = jpegs[index % len(jpegs)]
        wall, cpu = time.perf_counter(), time.process_time()
        estimator.estimate_bevs(estimator.warp(estimator.decode(data))[None])
        if index >= 3:  # the first runs allocate the session's buffers
            walls.append(time.perf_counter() - wall)
            cpus.append(time.process_time() - cpu)
    print(json.dumps({"wall_ms": 1000 * statistics.median(walls), "cpu_ms": 1000 * statistics.mean(cpus)}))


def run_stream(url: str, model_flag: list[str], rate: float | None, duration: float, out: Path) -> dict:
    import psutil

    command = [sys.executable, "-m", "siwnet.commands.stream", url, *model_flag, "-o", str(out), "--quiet"]
    if rate:
        command += ["--rate", str(rate)]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    child = psutil.Process(process.pid)
    started = time.monotonic()
    while not (out.exists() and out.stat().st_size):
        if process.poll() is not None or time.monotonic() - started > 120:
            raise SystemExit(f"siwnet-stream did not start: {process.communicate()[1]}")
        time.sleep(0.05)
    time.sleep(WARM_UP_S)
    window_start, cpu_start = time.monotonic(), child.cpu_times()
    samples = []  # (seconds into the window, rss)
    while time.monotonic() - window_start < duration:
        samples.append((time.monotonic() - window_start, child.memory_info().rss))
        time.sleep(min(1.0, max(0.0, duration - (time.monotonic() - window_start))))
    window_end, cpu_end = time.monotonic(), child.cpu_times()
    process.send_signal(signal.SIGTERM)
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise SystemExit(f"siwnet-stream exited {process.returncode}: {process.stderr.read()}")
    records = [json.loads(line) for line in out.read_text().splitlines()]
    steady = [r for r in records if r["capture_mono"] is not None and window_start <= r["capture_mono"] <= window_end]
    estimates = [r for r in steady if r["status"] in ("ok", "late")]
    seconds = window_end - window_start
    cpu = (cpu_end.user + cpu_end.system - cpu_start.user - cpu_start.system) / seconds
    first = 60.0 if seconds >= 120 else seconds / 2
    early_peak = max((rss for at, rss in samples if at <= first), default=0)
    return {
        "estimates_per_s": len(estimates) / seconds,
        "dropped": sum(r["dropped"] for r in steady),
        "received": sum(r["dropped"] for r in steady) + len(steady),
        "errors": sum(r["status"] == "error" for r in steady),
        "late": sum(r["status"] == "late" for r in steady),
        "age_p50": percentile([r["age_ms"] for r in estimates], 50),
        "age_p99": percentile([r["age_ms"] for r in estimates], 99),
        "latency_p50": percentile([r["latency_ms"] for r in estimates], 50),
        "latency_p99": percentile([r["latency_ms"] for r in estimates], 99),
        "cpu_cores": cpu,
        "peak_mb": usage.ru_maxrss / 1024,
        "rss_peak_mb": max(rss for _, rss in samples) / 2**20,
        "rss_early_peak_mb": early_peak / 2**20,
        "early_window_s": first,
        "seconds": seconds,
    }


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * len(ordered) + 0.5) - 1))]


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "_work":
        _work_child(sys.argv[2], int(sys.argv[3]), "--int8" in sys.argv[4:])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of steady running per stream run")
    parser.add_argument("--fps", type=float, default=30.0, help="the camera stand-in's frame rate")
    parser.add_argument("--frames", type=int, default=12, help="synthetic frames served in a loop")
    parser.add_argument("--rate", type=float, default=5.0, help="--rate of run (r)")
    parser.add_argument("--models", default="fp32,int8", help="bundled models to run: fp32, int8 or both")
    parser.add_argument("--work-frames", type=int, default=40, help="frames timed for (w)")
    args = parser.parse_args()
    from siwnet.runtime.machine import describe

    machine = describe()
    with tempfile.TemporaryDirectory() as work:
        folder = Path(work)
        jpegs = make_frames(folder / "synth", args.frames)
        rows = []
        with MjpegServer(jpegs, fps=args.fps) as server:
            for name in args.models.split(","):
                flag = MODELS[name]
                work_cost = measure_work(flag, folder / "synth", args.work_frames)
                free = run_stream(server.url, flag, None, args.duration, folder / f"{name}-free.jsonl")
                paced = run_stream(server.url, flag, args.rate, args.duration, folder / f"{name}-rate.jsonl")
                rows.append((name, work_cost, free, paced))
    print(
        f"machine: {machine['cpu']}, {machine['usable_cores']} usable cores, onnxruntime {machine['onnxruntime']}; "
        f"{args.frames} synthetic 1920x1024 frames at {args.fps:g} fps, {args.duration:g} s per run"
    )
    print()
    print(
        "| model | run | estimates/s | dropped / received | frame age p50 / p99 ms | latency p50 / p99 ms "
        "| CPU cores | peak MB | goal |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---|")
    for name, work_cost, free, paced in rows:
        print(
            f"| {name} | (w) decode + warp + inference | {1000 / work_cost['wall_ms']:.1f} | | | "
            f"{work_cost['wall_ms']:.1f} (median) | {work_cost['cpu_ms']:.1f} CPU ms/frame | | |"
        )
        for label, result in (("(s) free-running", free), (f"(r) --rate {args.rate:g}", paced)):
            goals = [
                f"age p99 {result['age_p99'] / work_cost['wall_ms']:.2f}x (w) "
                f"{'<=' if result['age_p99'] <= 1.5 * work_cost['wall_ms'] else '>'} 1.5x"
            ]
            if result is paced:
                # What the estimates made cost as (w): R/s of it when the rate is reached, less on a busy machine.
                budget = result["estimates_per_s"] * work_cost["cpu_ms"] / 1000
                goals.append(
                    f"CPU {result['cpu_cores'] / budget:.2f}x of {result['estimates_per_s']:.2f}/s of (w) "
                    f"{'<=' if result['cpu_cores'] <= 1.2 * budget else '>'} 1.2x"
                )
            growth = (
                result["rss_peak_mb"] / result["rss_early_peak_mb"] if result["rss_early_peak_mb"] else float("nan")
            )
            goals.append(
                f"RSS peak {growth:.3f}x of the first {result['early_window_s']:.0f} s "
                f"{'<=' if growth <= 1.1 else '>'} 1.1x"
            )
            print(
                f"| {name} | {label} | {result['estimates_per_s']:.2f} | {result['dropped']} / {result['received']} | "
                f"{result['age_p50']:.1f} / {result['age_p99']:.1f} | {result['latency_p50']:.1f} / "
                f"{result['latency_p99']:.1f} | {result['cpu_cores']:.3f} | {result['peak_mb']:.0f} | "
                f"{'; '.join(goals)} |"
            )


if __name__ == "__main__":
    main()
