"""siwnet-stream's estimate rate with a client fetching /api/frame.jpg in a loop, against none.

    python benchmarks/stream_http_client.py [--pairs 3] [--seconds 10] [--frames 700] [--int8]
                                            [--python OTHER/.venv/bin/python ...]

A video of the 8 example frames (1920x1024, MJPG .avi, --frames long) is run with
`siwnet-stream VIDEO --every-frame --http 127.0.0.1:PORT` (fp32 unless --int8), each run in
its own process, with no client, with one client in this process that asks for
/api/frame.jpg every 0.4 s (the page's pace), and with one that asks again as soon as each
answer arrives (a loop). The estimates per second are counted
from the record file over --seconds of the steady part (2 s after the first record). Each
--python (another checkout's interpreter, e.g. one before the render limit) is run too; all
configurations alternate within each pair (the order reversed every other pair). Prints each
run, then the medians and ratios.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import cv2

REPO = Path(__file__).resolve().parents[1]
WARM_UP_S = 2.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def write_video(path: Path, count: int) -> None:
    frames = [cv2.imread(str(p)) for p in sorted((REPO / "examples" / "frames").glob("*.jpg"))]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (1920, 1024))
    for index in range(count):
        writer.write(frames[index % len(frames)])
    writer.release()


def client(port: int, stop: threading.Event, counts: list[int], pause_s: float) -> None:
    while not stop.wait(pause_s):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/frame.jpg", timeout=10) as answer:
                answer.read()
            counts[0] += 1
        except OSError:
            time.sleep(0.01)  # before the first estimate: 404


PAUSES = {"none": None, "page": 0.4, "loop": 0.0}


def estimates_per_s(
    python: str, video: Path, out: Path, seconds: float, kind: str, model: list[str]
) -> tuple[float, int]:
    """(estimates per second over the steady window, requests the client made in it) of one run."""
    out.unlink(missing_ok=True)
    port = free_port()
    command = [
        python,
        "-m",
        "siwnet.commands.stream",
        str(video),
        "--every-frame",
        "--http",
        f"127.0.0.1:{port}",
        "-o",
        str(out),
        "--quiet",
        *model,
    ]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    stop, counts = threading.Event(), [0]
    thread = threading.Thread(target=client, args=(port, stop, counts, PAUSES[kind] or 0.0), daemon=True)
    try:
        deadline = time.monotonic() + 120
        while not (out.exists() and out.stat().st_size > 0):
            if process.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"siwnet-stream gave no record: {process.stderr.read()}")
            time.sleep(0.02)
        if PAUSES[kind] is not None:
            thread.start()
        time.sleep(WARM_UP_S)
        before, requests_before, start = out.read_bytes().count(b"\n"), counts[0], time.monotonic()
        time.sleep(seconds)
        records, wall = out.read_bytes().count(b"\n") - before, time.monotonic() - start
        requests = counts[0] - requests_before
        if process.poll() is not None:
            raise SystemExit("the video ended inside the window: give more --frames")
    finally:
        stop.set()
        process.terminate()
        process.wait(30)
    return records / wall, requests


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--frames", type=int, default=700, help="frames in the video (enough for the window)")
    parser.add_argument("--int8", action="store_true", help="the bundled int8 model (default: fp32)")
    parser.add_argument("--python", action="append", default=[], help="another interpreter to run as well")
    args = parser.parse_args()
    model = ["--int8"] if args.int8 else []
    pythons = [sys.executable, *args.python]
    configurations = [(python, kind) for python in pythons for kind in PAUSES]
    rates: dict[tuple[str, str], list[float]] = {c: [] for c in configurations}
    with tempfile.TemporaryDirectory() as folder:
        video = Path(folder) / "drive.avi"
        write_video(video, args.frames)
        for pair in range(args.pairs):
            order = configurations if pair % 2 == 0 else configurations[::-1]
            for python, kind in order:
                rate, requests = estimates_per_s(
                    python, video, Path(folder) / "records.jsonl", args.seconds, kind, model
                )
                rates[python, kind].append(rate)
                print(
                    f"pair {pair}: {python} {kind:<4} {rate:.1f} estimates/s"
                    + (f", {requests / args.seconds:.1f} frame answers/s" if kind != "none" else ""),
                    flush=True,
                )
    for python in pythons:
        alone, page, loop = (statistics.median(rates[python, kind]) for kind in PAUSES)
        print(
            f"{python}: median estimates/s: no client {alone:.1f}, a page's pace {page:.1f} "
            f"(ratio {page / alone:.3f}), a loop {loop:.1f} (ratio {loop / alone:.3f})"
        )


if __name__ == "__main__":
    main()
