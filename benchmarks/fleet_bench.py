"""`siwnet fleet` on a local Ray against `siwnet-infer`, on the same folder of 1920x1024 JPEGs.

    python benchmarks/fleet_bench.py [--frames DIR] [--count 400] [--repeats 3] [--model M] [--calib C]

Each run is its own process, the engines taking turns: siwnet-infer with 2 workers, then
siwnet fleet with a local Ray of 2 actors, then with 1 actor, --repeats times. Figures are
medians:
  - wall s: the whole command, start to exit (Ray's start and shutdown included for fleet);
  - frames/s: the command's own summary (siwnet-infer: from its first frame; fleet: from
    the job's submission, actor start included);
  - steady frames/s (fleet): rows after the first one, once the actors are up.
The goal is fleet >= 0.8 x siwnet-infer's frames/s on 2 cores; the 1-actor figure shows how
it scales. Without --frames, textured frames are made for the calibrated camera.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from infer_throughput import make_frames

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import DEFAULT_MODEL

BIN = Path(sys.executable).parent
RATE = re.compile(r"; ([\d.]+) frames/s")
STEADY = re.compile(r"([\d.]+) frames/s after the first row")


def run(command: list[str]) -> dict[str, float]:
    start = time.perf_counter()
    result = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if result.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed ({result.returncode}): {result.stderr.strip()[-500:]}")
    summary = result.stderr.strip().splitlines()[-1]
    steady = STEADY.search(summary)
    return {
        "wall": wall,
        "rate": float(RATE.search(summary).group(1)),
        "steady": float(steady.group(1)) if steady else float("nan"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=Path, help="folder of frames of the calibrated camera (default: made)")
    parser.add_argument("--count", type=int, default=400, help="frames to make without --frames")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--model", type=Path, default=Path(DEFAULT_MODEL))
    parser.add_argument("--calib", type=Path, default=Path(DEFAULT_CAMERA))
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="fleet-bench-") as scratch:
        scratch = Path(scratch)
        frames = args.frames
        if frames is None:
            frames = scratch / "frames"
            frames.mkdir()
            make_frames(frames, load_calibration(args.calib), args.count)
        count = sum(1 for p in frames.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
        common = ["--model", str(args.model), "--calib", str(args.calib)]
        engines = {
            "siwnet-infer, 2 workers": [
                str(BIN / "siwnet-infer"),
                str(frames),
                *common,
                "--workers",
                "2",
                "-o",
                str(scratch / "infer.csv"),
            ],
            "siwnet fleet, local Ray, 2 actors": [
                str(BIN / "siwnet"),
                "fleet",
                str(frames),
                *common,
                "--workers",
                "2",
                "-o",
                str(scratch / "fleet2.parquet"),
            ],
            "siwnet fleet, local Ray, 1 actor": [
                str(BIN / "siwnet"),
                "fleet",
                str(frames),
                *common,
                "--workers",
                "1",
                "-o",
                str(scratch / "fleet1.parquet"),
            ],
        }
        figures = {name: [] for name in engines}
        for _ in range(args.repeats):
            for name, command in engines.items():
                figures[name].append(run(command))

    infer = statistics.median(f["rate"] for f in figures["siwnet-infer, 2 workers"])
    print(f"{count} frames, {args.repeats} runs each, medians\n")
    print("| engine | wall s | frames/s | steady frames/s | vs siwnet-infer (frames/s) | vs siwnet-infer (steady) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, runs in figures.items():
        wall = statistics.median(f["wall"] for f in runs)
        rate = statistics.median(f["rate"] for f in runs)
        steady = statistics.median(f["steady"] for f in runs)
        steady_text = "" if steady != steady else f"{steady:.1f}"
        ratio_steady = "" if steady != steady else f"{steady / infer:.2f}"
        print(f"| {name} | {wall:.1f} | {rate:.1f} | {steady_text} | {rate / infer:.2f} | {ratio_steady} |")


if __name__ == "__main__":
    main()
