"""JPEG decode speed: OpenCV against the runtime's libjpeg-turbo decode, and what it gives siwnet-infer.

    python benchmarks/decode_speed.py [--frames DIR] [--rounds 5] [--copies 8] [--quick]

Measures in one run, on the same folder of 1920x1024 JPEG frames (default: examples/frames):
  (a) milliseconds per frame, one thread, median over frames and rounds, of
      `cv2.imdecode` alone, the runtime's decode through OpenCV (SIWNET_JPEG_DECODER=opencv:
      header check, structure walk, cv2.imdecode) and the runtime's decode through
      libjpeg-turbo (simplejpeg, strict, into a preallocated buffer), each in its own worker
      process, the workers taking turns round by round;
  (b) `siwnet-infer --int8` frames per second (its own summary line, model load excluded)
      on a folder of --copies copies of each frame, with the OpenCV decode and with the
      libjpeg-turbo decode, alternating, median of --rounds runs each.
Goals: (a) libjpeg-turbo <= 0.5 x cv2.imdecode; (b) libjpeg-turbo >= 1.3 x OpenCV.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DECODERS = ("cv2.imdecode", "runtime, OpenCV", "runtime, libjpeg-turbo")


def worker(decoder: str, frames: list[str], passes: int) -> None:
    """One decoder's milliseconds per frame, printed as a JSON list (runs in its own process)."""
    import cv2
    import numpy as np

    cv2.setNumThreads(1)
    from siwnet.runtime import frames as frame_decoding

    datas = [Path(path).read_bytes() for path in frames]
    out = None
    if decoder == "runtime, libjpeg-turbo":
        header = frame_decoding.probe_header(datas[0])
        out = np.empty((header.height, header.width, 3), np.uint8)
    times = []
    for _ in range(passes + 1):  # the first pass warms up
        for data in datas:
            start = time.perf_counter()
            if decoder == "cv2.imdecode":
                cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            else:
                frame_decoding.decode_frame(data, out=out)
            times.append((time.perf_counter() - start) * 1000)
    print(json.dumps(times[len(datas) :]))


def decode_times(frames: list[str], rounds: int, passes: int) -> dict[str, list[float]]:
    times = {decoder: [] for decoder in DECODERS}
    for round_index in range(rounds):
        order = DECODERS[round_index % 3 :] + DECODERS[: round_index % 3]  # no decoder always first
        for decoder in order:
            env = dict(os.environ, SIWNET_JPEG_DECODER="opencv" if decoder == "runtime, OpenCV" else "")
            result = subprocess.run(
                [sys.executable, __file__, "--worker", decoder, *frames, "--passes", str(passes)],
                capture_output=True,
                text=True,
                env=env,
                check=True,
            )
            times[decoder].extend(json.loads(result.stdout))
    return times


def infer_rates(folder: Path, rounds: int) -> dict[str, list[float]]:
    rates = {"OpenCV": [], "libjpeg-turbo": []}
    infer = shutil.which("siwnet-infer", path=str(Path(sys.executable).parent)) or "siwnet-infer"
    for round_index in range(rounds):
        order = list(rates) if round_index % 2 == 0 else list(rates)[::-1]
        for decoder in order:
            env = dict(os.environ, SIWNET_JPEG_DECODER="opencv" if decoder == "OpenCV" else "")
            result = subprocess.run(
                [infer, str(folder), "--int8", "-o", os.devnull, "--format", "csv"],
                capture_output=True,
                text=True,
                env=env,
            )
            found = re.search(r"([0-9.]+) frames/s", result.stderr)
            if result.returncode != 0 or not found:
                raise SystemExit(f"siwnet-infer failed: {result.stderr.strip()}")
            rates[decoder].append(float(found.group(1)))
    return rates


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=Path, default=REPO / "examples" / "frames", help="folder of JPEG frames")
    parser.add_argument("--rounds", type=int, default=5, help="turns of each decoder and of each siwnet-infer run")
    parser.add_argument("--passes", type=int, default=4, help="passes over the frames per decode turn")
    parser.add_argument("--copies", type=int, default=8, help="copies of each frame in the siwnet-infer folder")
    parser.add_argument("--quick", action="store_true", help="a few seconds: checks the script, not the speed")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args, rest = parser.parse_known_args()
    if args.worker:
        worker(args.worker, rest, args.passes)
        return 0
    if args.quick:
        args.rounds, args.passes, args.copies = 2, 1, 1
    frames = sorted(str(p) for p in args.frames.iterdir() if p.suffix.lower() in (".jpg", ".jpeg"))
    if not frames:
        raise SystemExit(f"no JPEG frames in {args.frames}")
    times = decode_times(frames, args.rounds, args.passes)
    with tempfile.TemporaryDirectory(prefix="decode-speed-") as scratch:
        for index, frame in enumerate(frames):
            for copy in range(args.copies):
                shutil.copy(frame, Path(scratch) / f"{index:03d}-{copy:03d}.jpg")
        rates = infer_rates(Path(scratch), args.rounds)

    load = os.getloadavg()[0]
    median = {decoder: statistics.median(values) for decoder, values in times.items()}
    print(f"{len(frames)} frames from {args.frames}, {args.rounds} rounds, load average {load:.1f} at the end\n")
    print("| decode, one thread | median ms | p90 ms | vs cv2.imdecode |")
    print("| --- | ---: | ---: | ---: |")
    for decoder, values in times.items():
        p90 = sorted(values)[int(0.9 * (len(values) - 1))]
        print(f"| {decoder} | {median[decoder]:.2f} | {p90:.2f} | {median[decoder] / median['cv2.imdecode']:.2f} |")
    print(f"\n| siwnet-infer --int8, {len(frames) * args.copies} frames | frames/s (median) | runs | vs OpenCV |")
    print("| --- | ---: | --- | ---: |")
    base = statistics.median(rates["OpenCV"])
    for decoder, values in rates.items():
        rate = statistics.median(values)
        print(f"| {decoder} decode | {rate:.1f} | {', '.join(f'{v:.1f}' for v in values)} | {rate / base:.2f} |")
    ratio = median["runtime, libjpeg-turbo"] / median["cv2.imdecode"]
    speedup = statistics.median(rates["libjpeg-turbo"]) / base
    print(
        f"\ngoals: decode {ratio:.2f} x cv2.imdecode (<= 0.5: {'met' if ratio <= 0.5 else 'missed'}); "
        f"siwnet-infer {speedup:.2f} x (>= 1.3: {'met' if speedup >= 1.3 else 'missed'})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
