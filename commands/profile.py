"""`siwnet profile`: per-stage latency of the inference path on pinned cores.

    siwnet profile --model fp32.onnx int8.onnx --calib camera.yaml --images frames/ --cores 2
    siwnet profile --raw --cores 1 --threads 1      # BGR arrays: checks + warp + inference, no decode

Pins itself (and so its workers) to the first N allowed cores, warms up, then times
read, decode, frame checks, warp, inference and the whole frame, one frame after another (--raw: the
frames are decoded before timing and only checks, warp, inference and the frame are timed, the
budget of frames from a camera driver). Each model runs in its own worker process; with
two models the workers take turns in short blocks, so both see the same machine state,
and the ratio is printed. The load average before and after stands beside the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands import options
from siwnet.commands.options import UsageError
from siwnet.models import DEFAULT_MODEL
from siwnet.profiler.pinned_workers import CoreChoiceError, choose_cores, parse_cores
from siwnet.profiler.profiling import ProfileError, format_table, profile


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Per-stage latency (read, decode, checks, warp, inference, frame) "
        "on pinned cores; two models are measured alternately and compared.",
    )
    parser.add_argument(
        "--model",
        nargs="+",
        action="extend",
        type=Path,
        metavar="M",
        help="one or two ONNX models (default: the bundled demo model)",
    )
    options.add_calibration(parser)
    parser.add_argument(
        "--images",
        type=Path,
        metavar="DIR",
        help="folder of frames of that camera (default: synthetic textured JPEG frames)",
    )
    parser.add_argument("--cores", default="2", help="pin to this many cores (default 2), or to a list: 2,3")
    parser.add_argument("--runs", type=int, default=200, help="timed frames per model (default 200)")
    parser.add_argument("--warmup", type=int, default=10, help="untimed frames per model first (default 10)")
    options.add_session(parser, threads="one per pinned core")
    options.add_decode(parser, max_pixels=False)
    parser.add_argument(
        "--skip-self-test",
        action="store_true",
        help="do not check the models' graph hash and known answers when they open (experiments only)",
    )
    parser.add_argument(
        "--raw",
        action="store_true",
        help="time BGR frames in memory (checks + warp + inference, no read or decode), as a camera "
        "driver delivers them; the frames are decoded once beforehand, at full size",
    )
    parser.add_argument(
        "--json",
        metavar="FILE",
        help="also write the figures as JSON to FILE ('-': stdout, the table then goes to stderr)",
    )
    parser.add_argument("--ort-profile", type=Path, metavar="FILE", help="save onnxruntime's own trace (JSON) to FILE")
    return parser


def checked_arguments(args) -> tuple[list[Path], Path, list[int]]:
    """The models, calibration file and cores to profile, or UsageError naming the option."""
    models = args.model or [Path(DEFAULT_MODEL)]
    if len(models) > 2:
        raise UsageError(f"--model: give one or two models, not {len(models)}")
    for model in models:
        if not model.is_file():
            raise UsageError(f"{model}: model file not found" + ("" if args.model else "; give one with --model"))
    calib = args.calib or Path(DEFAULT_CAMERA)
    if not calib.is_file():
        raise UsageError(f"{calib}: calibration file not found")
    for name, least in (("runs", 1), ("warmup", 0), ("threads", 1)):
        if getattr(args, name) is not None and getattr(args, name) < least:
            raise UsageError(f"--{name} {getattr(args, name)}: must be at least {least}")
    try:
        cores = choose_cores(parse_cores(args.cores))
    except CoreChoiceError as error:
        raise UsageError(f"--cores {args.cores}: {error}") from None
    return models, calib, cores


def main(argv: list[str] | None = None, prog: str = "siwnet profile") -> int:
    args = build_parser(prog).parse_args(sys.argv[1:] if argv is None else argv)
    try:
        models, calib, cores = checked_arguments(args)
        if args.skip_self_test:
            options.say_self_test_skipped(prog)
        with tempfile.TemporaryDirectory(prefix="siwnet-profile-") as scratch:
            report = profile(
                models,
                calib=calib,
                images=args.images,
                cores=cores,
                threads=args.threads or len(cores),
                runs=args.runs,
                warmup=args.warmup,
                provider=args.provider,
                decode=args.decode,
                ort_profile=args.ort_profile,
                scratch=Path(scratch),
                raw=args.raw,
                self_test=not args.skip_self_test,
            )
    except (UsageError, ProfileError) as error:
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
