"""`siwnet fleet`: siwnet-infer's estimate for many frames on Ray Data, locally or on a cluster.

    siwnet fleet frames/ 'drive-*/*.jpg' manifest.csv s3://bucket/drive7/ --calib cam.yaml -o results.parquet
    siwnet fleet frames/ --calib cam.yaml -o results.parquet --address HEAD:6379

One row per input, siwnet-infer's columns and error rows (docs/fleet.md). Everything that
can be checked on this machine (inputs, model, calibration, output) is checked before
Ray starts. Exit codes as siwnet-infer: 0 all ok, 1 some failed, 2 nothing could run.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from siwnet.calibration.calibration import CalibrationError
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.model_contract import ModelContractError
from siwnet.models import DEFAULT_MODEL
from siwnet.runtime.estimator import DECODE_CHOICES, CalibrationMismatchError, FrictionEstimator
from siwnet.runtime.frames import DEFAULT_MAX_PIXELS
from siwnet.runtime.machine import usable_cores
from siwnet.runtime.session import ProviderError, SessionSettings
from siwnet.stop_signals import StopRequested, stop_on_signals

PROG = "siwnet fleet"


class RunRefused(Exception):
    """Something keeps the run from starting: one line, exit code 2."""


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Estimate road friction for many frames on Ray Data: a local Ray, or a cluster with --address.",
        epilog="Exit codes: 0 all inputs ok, 1 some inputs failed, 2 nothing could run.",
    )
    parser.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="image files, folders, globs ('dir/*.jpg', quoted), manifest .csv files of paths, "
                        "or URIs pyarrow opens (s3://, gs://, hdfs://, file://)")
    parser.add_argument("--model", type=Path, help="ONNX model (default: the bundled demo model)")
    parser.add_argument("--calib", type=Path, help="camera calibration file (default: the bundled camera)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="results .parquet, .csv or .jsonl")
    parser.add_argument("--format", choices=("parquet", "csv", "jsonl"),
                        help="output format (default: from the -o extension)")
    parser.add_argument("--address", help="Ray cluster to run on (default: $RAY_ADDRESS, else a local Ray "
                        "started inside this command)")
    parser.add_argument("--workers", type=int, help="scoring actors, one CPU each (default: every CPU of the "
                        "local machine or of the cluster)")
    parser.add_argument("--batch", type=int, default=1, help="frames per model run (default 1)")
    parser.add_argument("-r", "--recursive", action="store_true", help="descend into sub-folders (and ** in globs)")
    parser.add_argument("--decode", choices=DECODE_CHOICES, default="auto",
                        help="auto: decode JPEGs at reduced size where the calibration allows it (default)")
    parser.add_argument("--max-pixels", type=int, default=DEFAULT_MAX_PIXELS,
                        help="refuse frames larger than this (default 40e6)")
    parser.add_argument("--ray-log", type=Path, help="where Ray's own output goes (default: OUTPUT.ray.log)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr")
    return parser


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    args = build_parser(prog).parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return _run(args, prog)
    except RunRefused as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace, prog: str) -> int:
    for name, value in (("--workers", args.workers), ("--batch", args.batch), ("--max-pixels", args.max_pixels)):
        if value is not None and value < 1:
            raise RunRefused(f"{name} must be at least 1, not {value}")
    try:
        from siwnet.fleet.output import FleetWriter, output_format
        from siwnet.fleet.sources import InputError, collect_sources
    except ImportError as error:
        raise RunRefused(f"needs the [fleet] extra ({error.name} is not installed); "
                         "install it with: pip install 'siwnet[fleet]'") from None
    try:
        fmt = args.format or output_format(args.output)
        sources = collect_sources(args.inputs, args.recursive)
    except (ValueError, InputError) as error:
        raise RunRefused(str(error)) from None
    if not sources:
        raise RunRefused(f"no images in {', '.join(args.inputs)}" + ("" if args.recursive else
                                                                     " (use --recursive for sub-folders)"))
    model, calibration = _checked_model_and_calibration(args.model, args.calib, args.decode, args.max_pixels)
    try:
        import ray  # noqa: F401  (checked here, before the output file is created)

        from siwnet.fleet.job import run_fleet
        from siwnet.fleet.ray_session import RayStartError, ray_output_to, ray_session
    except ImportError as error:
        raise RunRefused(f"needs the [fleet] extra ({error.name} is not installed); "
                         "install it with: pip install 'siwnet[fleet]'") from None
    address = args.address or os.environ.get("RAY_ADDRESS") or None
    folder = args.output.parent
    if args.output.is_dir() or (folder.exists() and not os.access(folder, os.W_OK)):
        raise RunRefused(f"cannot write the output {args.output}: "
                         + ("is a folder" if args.output.is_dir() else "permission denied"))

    log_path = args.ray_log or args.output.with_name(args.output.name + ".ray.log")
    with ray_output_to(log_path) as messages:
        try:
            with ray_session(address, max(usable_cores(), args.workers or 0)) as resources, stop_on_signals():
                cpus = int(resources.get("CPU", 1))
                workers = args.workers or cpus
                if workers > cpus:
                    raise RunRefused(f"--workers {workers}: the {'cluster' if address else 'local Ray'} has "
                                     f"{cpus} CPUs, one per worker")
                try:
                    writer = FleetWriter(args.output, fmt)
                except OSError as error:
                    raise RunRefused(f"cannot write the output {args.output}: {error.strerror or error}") from None
                with writer:
                    summary = run_fleet(sources, model, calibration, writer.write, workers, args.batch,
                                        args.decode, args.max_pixels)
        except RayStartError as error:
            print(f"{prog}: {error} (Ray's output: {log_path})", file=messages)
            return 2
        except StopRequested as stop:
            print(f"{prog}: stopped by signal {stop.signum}; the rows written so far are in {args.output}",
                  file=messages)
            return 128 + stop.signum
        except RunRefused as error:
            print(f"{prog}: {error}", file=messages)
            return 2
        if not args.quiet:
            print(f"{prog}: {summary.describe()}; {workers} worker(s); Ray's output in {log_path}", file=messages)
    return 1 if summary.failed else 0


def _checked_model_and_calibration(model: Path | None, calibration: Path | None, decode: str, max_pixels: int):
    """The model's bytes and the calibration, both checked as siwnet-infer checks them (RunRefused if not)."""
    model = model or Path(DEFAULT_MODEL)
    calibration = calibration or Path(DEFAULT_CAMERA)
    if not calibration.is_file():
        raise RunRefused(f"calibration file not found: {calibration}")
    try:
        estimator = FrictionEstimator(model, calibration, settings=SessionSettings(intra_op_threads=1),
                                      decode=decode, max_pixels=max_pixels)
        return model.read_bytes(), estimator.calibration
    except (ModelContractError, CalibrationError, CalibrationMismatchError, ProviderError) as error:
        raise RunRefused(str(error)) from None
    except OSError as error:
        raise RunRefused(f"cannot read {model}: {error.strerror or error}") from None


if __name__ == "__main__":
    raise SystemExit(main())
