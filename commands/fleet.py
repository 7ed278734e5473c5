"""`siwnet fleet`: siwnet-infer's estimate for many frames on Ray Data, locally or on a cluster.

    siwnet fleet frames/ 'drive-*/*.jpg' manifest.csv s3://bucket/drive7/ --calib cam.yaml -o results.parquet
    siwnet fleet frames/ --calib cam.yaml -o results.parquet --address HEAD:6379

One row per input, siwnet-infer's columns and error rows (docs/fleet.md). Everything that
can be checked on this machine (inputs, model, calibration, output) is checked before
Ray starts. Exit codes as siwnet-infer: 0 all ok, 1 some failed, 2 nothing could run.
"""

from __future__ import annotations

import argparse
import math
import os
import stat
import sys
import tempfile
from pathlib import Path

from siwnet.batch.frame_timeout import DEFAULT_FRAME_TIMEOUT
from siwnet.commands import options
from siwnet.commands.model_choice import open_estimator
from siwnet.commands.options import UsageError
from siwnet.regular_files import OutputError
from siwnet.runtime.machine import usable_cores
from siwnet.stop_signals import StopSignalError, stop_on_signals

PROG = "siwnet fleet"


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Estimate road friction for many frames on Ray Data: a local Ray, or a cluster with --address.",
        epilog="Exit codes: 0 all inputs ok, 1 some inputs failed, 2 nothing could run.",
    )
    parser.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help="image files, folders, globs ('dir/*.jpg', quoted), manifest .csv files of paths, "
        "or URIs pyarrow opens (s3://, gs://, hdfs://, file://)",
    )
    options.add_model(parser, int8=False)
    options.add_calibration(parser)
    options.add_trust(parser)
    options.add_output(parser, required=True, help="results .parquet, .csv or .jsonl")
    parser.add_argument(
        "--format", choices=("parquet", "csv", "jsonl"), help="output format (default: from the -o extension)"
    )
    parser.add_argument(
        "--address", help="Ray cluster to run on (default: $RAY_ADDRESS, else a local Ray started inside this command)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        help="scoring actors, one CPU each (default: every CPU of the local machine or of the cluster)",
    )
    parser.add_argument("--batch", type=int, default=1, help="frames per model run (default 1)")
    parser.add_argument("-r", "--recursive", action="store_true", help="descend into sub-folders (and ** in globs)")
    options.add_decode(parser)
    parser.add_argument(
        "--frame-timeout",
        type=float,
        default=DEFAULT_FRAME_TIMEOUT,
        metavar="SECONDS",
        help=f"stop a model run that takes longer than this per frame; its frames get error rows "
        f"(default {DEFAULT_FRAME_TIMEOUT:g}; 0: no limit)",
    )
    parser.add_argument(
        "--ray-log",
        type=Path,
        help="where Ray's own output goes (default: OUTPUT.ray.log; "
        "a new file in the temporary folder when OUTPUT is a device or FIFO)",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr")
    return parser


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    args = build_parser(prog).parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return _run(args, prog)
    except UsageError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace, prog: str) -> int:
    options.check_counts(workers=args.workers, batch=args.batch, max_pixels=args.max_pixels)
    if not (math.isfinite(args.frame_timeout) and args.frame_timeout >= 0):
        raise UsageError(f"--frame-timeout must be a number of seconds >= 0 (0: no limit), not {args.frame_timeout}")
    try:
        from siwnet.fleet.inputs import FleetError, expand_inputs, is_uri
        from siwnet.fleet.output import FleetWriter, check_not_an_input, output_format
    except ImportError as error:
        raise UsageError(
            f"needs the [fleet] extra ({error.name} is not installed); install it with: pip install 'siwnet[fleet]'"
        ) from None
    try:
        fmt = args.format or output_format(args.output)
        locations = expand_inputs(args.inputs, args.recursive)
    except (ValueError, FleetError) as error:
        raise UsageError(str(error)) from None
    if not locations:
        raise UsageError(
            f"no images in {', '.join(args.inputs)}" + ("" if args.recursive else " (use --recursive for sub-folders)")
        )
    if args.skip_self_test:
        options.say_self_test_skipped(prog)
    trust = options.trust_policy(args.trusted_key)
    model, calibration = _checked_model_and_calibration(
        args.model, args.calib, args.decode, args.max_pixels, not args.skip_self_test, trust
    )
    local = [a for a in args.inputs if not is_uri(a) and os.path.isfile(a)]  # files and manifests
    local += [location for _, location in locations if not is_uri(location)]
    local += [path for path in (args.model, args.calib) if path is not None]
    log_path = args.ray_log or _ray_log_beside(args.output)
    try:
        check_not_an_input(args.output, local)
        if log_path is not None:
            check_not_an_input(log_path, local + [args.output])
    except OutputError as error:
        raise UsageError(str(error)) from None
    try:
        import ray  # noqa: F401  (checked here, before the output file is created)

        from siwnet.fleet.job import run_fleet
        from siwnet.fleet.ray_session import ray_output_to, ray_session
    except ImportError as error:
        raise UsageError(
            f"needs the [fleet] extra ({error.name} is not installed); install it with: pip install 'siwnet[fleet]'"
        ) from None
    address = args.address or os.environ.get("RAY_ADDRESS") or None
    folder = args.output.parent
    if args.output.is_dir() or (folder.exists() and not os.access(folder, os.W_OK)):
        raise UsageError(
            f"cannot write the output {args.output}: "
            + ("is a folder" if args.output.is_dir() else "permission denied")
        )

    log_path = log_path or _temporary_ray_log()
    with ray_output_to(log_path) as messages:
        try:
            with ray_session(address, max(usable_cores(), args.workers or 0)) as resources, stop_on_signals():
                cpus = int(resources.get("CPU", 1))
                workers = args.workers or cpus
                if workers > cpus:
                    raise UsageError(
                        f"--workers {workers}: the {'cluster' if address else 'local Ray'} has "
                        f"{cpus} CPUs, one per worker"
                    )
                if args.skip_self_test:  # the Ray log tells it too
                    options.say_self_test_skipped(prog)
                try:
                    writer = FleetWriter(args.output, fmt, self_test_skipped=args.skip_self_test)
                except OutputError as error:  # another run holds it
                    raise UsageError(str(error)) from None
                except OSError as error:
                    raise UsageError(f"cannot write the output {args.output}: {error.strerror or error}") from None
                with writer:
                    summary = run_fleet(
                        locations,
                        model,
                        calibration,
                        writer.write,
                        workers,
                        args.batch,
                        args.decode,
                        args.max_pixels,
                        args.frame_timeout or None,
                        self_test=not args.skip_self_test,
                        trust=trust,
                    )
        except FleetError as error:
            print(f"{prog}: {error} (Ray's output: {log_path})", file=messages)
            return 2
        except StopSignalError as stop:
            print(
                f"{prog}: stopped by signal {stop.signum}; the rows written so far are in {args.output}", file=messages
            )
            return 128 + stop.signum
        except UsageError as error:
            print(f"{prog}: {error}", file=messages)
            return 2
        if not args.quiet:
            print(
                f"{prog}: {summary.describe()}; {workers} worker(s); Ray's output in {log_path}"
                + ("; model self-test skipped" if args.skip_self_test else ""),
                file=messages,
            )
    return 1 if summary.failed else 0


def _ray_log_beside(output: Path) -> Path | None:
    """OUTPUT.ray.log beside a result file; None for a device or FIFO output (-o /dev/null), whose
    folder is not the place for a file of ours."""
    try:
        status = os.stat(output)
    except OSError:
        status = None
    if status is None or stat.S_ISREG(status.st_mode):
        return output.with_name(output.name + ".ray.log")
    return None


def _temporary_ray_log() -> Path:
    """A new file of its own in the temporary folder."""
    descriptor, name = tempfile.mkstemp(prefix="siwnet-fleet-", suffix=".ray.log")
    os.close(descriptor)
    return Path(name)


def _checked_model_and_calibration(
    model: Path | None, calibration: Path | None, decode: str, max_pixels: int, self_test: bool = True, trust=None
):
    """The model's bytes and the calibration, both checked as siwnet-infer checks them (UsageError if not).

    Under a trust policy: the model and camera files as read and checked here, with their signatures, for
    the actors to check again (a baked model's own calibration travels in the model)."""
    estimator = open_estimator(model, False, calibration, "cpu", 1, decode, max_pixels, self_test, trust)
    if trust is not None:
        return estimator.model_file, estimator.calibration_file or estimator.calibration
    try:
        return estimator.model_path.read_bytes(), estimator.calibration
    except OSError as error:
        raise UsageError(f"cannot read {estimator.model_path}: {error.strerror or error}") from None


if __name__ == "__main__":
    raise SystemExit(main())
