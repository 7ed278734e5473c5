"""siwnet-stream's CPU use with and without --http when no page is open (the page must cost nothing unwatched).

    python benchmarks/stream_http_cpu.py [--pairs 5] [--seconds 20] [--rate 5] [--fps 30] [--int8] [--threads N]

The 8 example frames (1920x1024 JPEG) are served as a 30 fps MJPEG stream on 127.0.0.1 by
benchmarks/mjpeg_server.py in this process. Each run is `siwnet-stream URL --rate R` in its
own process, with and without `--http 127.0.0.1:PORT`, alternating, --pairs times each; its CPU
time (user + system, all threads, psutil) is read over --seconds of the steady part, from
2 s after its first record. Prints each run, and the medians and their ratios of CPU cores
and of CPU ms per record (the fair one where a busy machine keeps the run below --rate).
"""

from __future__ import annotations

import argparse
import socket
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


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def cpu_cores(url: str, rate: float, seconds: float, http: bool, out: Path, model: list[str]) -> tuple[float, int]:
    """(CPU cores used over the steady window, records in that window) of one siwnet-stream run."""
    import psutil

    out.unlink(missing_ok=True)
    command = [
        sys.executable,
        "-m",
        "siwnet.commands.stream",
        url,
        "--rate",
        str(rate),
        "-o",
        str(out),
        "--quiet",
        *model,
    ]
    if http:
        command += ["--http", f"127.0.0.1:{free_port()}"]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    try:
        child = psutil.Process(process.pid)
        deadline = time.monotonic() + 120
        while not (out.exists() and out.stat().st_size > 0):
            if process.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"siwnet-stream gave no record: {process.stderr.read()}")
            time.sleep(0.05)
        time.sleep(WARM_UP_S)
        lines_before = out.read_text().count("\n")
        start, cpu_start = time.monotonic(), sum(child.cpu_times()[:4])
        time.sleep(seconds)
        cpu, wall = sum(child.cpu_times()[:4]) - cpu_start, time.monotonic() - start
        records = out.read_text().count("\n") - lines_before
    finally:
        process.terminate()
        process.wait(30)
    return cpu / wall, records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--rate", type=float, default=5.0)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--int8", action="store_true", help="the bundled int8 model (default: fp32)")
    parser.add_argument("--threads", type=int, help="siwnet-stream --threads (default: its own)")
    args = parser.parse_args()
    model = (["--int8"] if args.int8 else []) + (["--threads", str(args.threads)] if args.threads else [])
    frames = [p.read_bytes() for p in sorted((BENCHMARKS.parent / "examples" / "frames").glob("*.jpg"))]
    runs = {False: [], True: []}
    per_record = {False: [], True: []}
    with MjpegServer(frames, fps=args.fps) as camera, tempfile.TemporaryDirectory() as folder:
        for pair in range(args.pairs):
            for http in (False, True) if pair % 2 == 0 else (True, False):
                cores, records = cpu_cores(
                    camera.url, args.rate, args.seconds, http, Path(folder) / "records.jsonl", model
                )
                runs[http].append(cores)
                per_record[http].append(1000 * cores * args.seconds / max(records, 1))
                print(
                    f"pair {pair}: {'--http' if http else 'plain '} {cores:.4f} cores, {records} records "
                    f"in {args.seconds:g} s, {per_record[http][-1]:.1f} CPU ms per record",
                    flush=True,
                )
    plain, served = statistics.median(runs[False]), statistics.median(runs[True])
    print(
        f"median CPU: without --http {plain:.4f} cores, with --http (no page open) {served:.4f} cores; "
        f"ratio {served / plain:.3f} ({100 * (served / plain - 1):+.1f}%)"
    )
    plain, served = statistics.median(per_record[False]), statistics.median(per_record[True])
    print(
        f"median CPU per record: without --http {plain:.1f} ms, with --http (no page open) {served:.1f} ms; "
        f"ratio {served / plain:.3f} ({100 * (served / plain - 1):+.1f}%)"
    )


if __name__ == "__main__":
    main()
