"""`siwnet profile`: per-stage latency of the inference path on pinned cores.

    siwnet profile --model fp32.onnx int8.onnx --calib camera.yaml --images frames/ --cores 2

Pins itself (and so its workers) to the first N allowed cores, warms up, then times
read, decode, warp, inference and the whole frame, one frame after another. Each
model runs in its own worker process; with two models the workers take turns in
short blocks, so both see the same machine state, and the ratio is printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from siwnet.runtime.profiling import ProfileRefused, format_table, profile


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description="Per-stage latency (read, decode, warp, inference, frame) "
                                     "on pinned cores; two models are measured alternately and compared.")
    parser.add_argument("--model", nargs="+", action="extend", type=Path, metavar="M",
                        help="one or two ONNX models (default: the bundled demo model)")
    parser.add_argument("--calib", type=Path, help="camera calibration file (default: the bundled camera)")
    parser.add_argument("--images", type=Path, metavar="DIR",
                        help="folder of frames of that camera (default: synthetic textured JPEG frames)")
    parser.add_argument("--cores", default="2", help="pin to this many cores (default 2), or to a list: 2,3")
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads (default 2)")
    parser.add_argument("--runs", type=int, default=200, help="timed frames per model (default 200)")
    parser.add_argument("--warmup", type=int, default=10, help="untimed frames per model first (default 10)")
    parser.add_argument("--provider", default="cpu", help="execution provider (default cpu)")
    parser.add_argument("--decode", choices=("auto", "full"), default="auto",
                        help="auto: reduced JPEG decode where the calibration allows it, as siwnet-infer does")
    parser.add_argument("--json", metavar="FILE", help="also write the figures as JSON to FILE ('-': stdout, "
                        "the table then goes to stderr)")
    parser.add_argument("--ort-profile", type=Path, metavar="FILE", help="save onnxruntime's own trace (JSON) to FILE")
    return parser


def main(argv: list[str] | None = None, prog: str = "siwnet profile") -> int:
    args = build_parser(prog).parse_args(sys.argv[1:] if argv is None else argv)
    try:
        with tempfile.TemporaryDirectory(prefix="siwnet-profile-") as scratch:
            report = profile(args, Path(scratch))
    except ProfileRefused as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    table = format_table(report)
    if args.json == "-":
        print(table, file=sys.stderr)
        print(json.dumps(report, indent=2))
    else:
        print(table)
        if args.json:
            Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


