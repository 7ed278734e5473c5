"""`siwnet-infer`: friction with its interval for image files and folders.

    siwnet-infer frames/ --calib camera.yaml -o results.csv

One row per input (docs/inference.md), in sorted order, flushed as written. Bad
inputs get a row with status `error` and never stop the run. Exit codes: 0 all
inputs ok, 1 some failed, 2 nothing could run (bad model, calibration or arguments).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
from pathlib import Path

from siwnet.batch import results
from siwnet.batch.folder_run import RunSummary, run_folder
from siwnet.batch.frame_timeout import DEFAULT_FRAME_TIMEOUT
from siwnet.batch.frame_times import DriveResume, FrameTimesError, frame_times, time_order, unlisted
from siwnet.batch.inputs import Inputs, find_inputs
from siwnet.batch.resume_check import ResumeMismatchError
from siwnet.commands import options, ros_options
from siwnet.commands.model_choice import open_estimator
from siwnet.commands.options import UsageError
from siwnet.regular_files import OutputError
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.frames import IMAGE_SUFFIXES
from siwnet.runtime.fusion import DriveFilter
from siwnet.runtime.jpeg_decoding import decoder_warning
from siwnet.runtime.machine import usable_cores
from siwnet.text_escape import escape_text

PROG = "siwnet-infer"


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Estimate road friction (with a 90% interval) for camera frames: image files or folders.",
        epilog="Exit codes: 0 all inputs ok, 1 some inputs failed, 2 nothing could run.",
    )
    parser.add_argument(
        "paths",
        nargs="*",
        metavar="PATH",
        help="image files (JPEG, PNG, TIFF, BMP, WebP, PPM/PGM) "
        "or folders of them, or ROS bags (.bag, .mcap, .db3, a ROS 2 bag folder)",
    )
    options.add_model(parser)
    options.add_calibration(parser)
    options.add_trust(parser)
    options.add_output(parser, help="results.csv or results.jsonl (default: CSV on stdout)")
    parser.add_argument(
        "--format", choices=("csv", "jsonl", "mcap"), help="output format (default: from the -o extension)"
    )
    ros_options.add_topics(parser)
    parser.add_argument("-r", "--recursive", action="store_true", help="descend into sub-folders")
    parser.add_argument("--resume", action="store_true", help="skip inputs that already have an ok row in -o")
    parser.add_argument("--render", type=Path, metavar="DIR", help="write an annotated picture per frame to DIR")
    options.add_session(parser, threads="usable cores / workers, at least 1")
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="frames run in parallel, each wholly on one thread (default: one per usable core)",
    )
    parser.add_argument("--batch", type=int, default=1, help="frames per model run (default 1)")
    options.add_decode(parser)
    parser.add_argument(
        "--frame-timeout",
        type=float,
        default=DEFAULT_FRAME_TIMEOUT,
        metavar="SECONDS",
        help=f"stop a model run that takes longer than this per frame; its frames get error rows "
        f"(default {DEFAULT_FRAME_TIMEOUT:g}; 0: no limit)",
    )
    progress = parser.add_mutually_exclusive_group()
    progress.add_argument(
        "--progress",
        dest="progress",
        action="store_true",
        default=None,
        help="show a progress bar on stderr (default: when stderr is a terminal)",
    )
    progress.add_argument("--no-progress", dest="progress", action="store_false")
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr")
    smoothing = parser.add_argument_group("fusion along a drive (docs/uncertainty.md)")
    smoothing.add_argument(
        "--smooth",
        type=float,
        metavar="SECONDS",
        help="fuse each frame with the frames before it, taken in time order; a gap longer than SECONDS starts afresh",
    )
    smoothing.add_argument(
        "--times",
        type=Path,
        metavar="CSV",
        help="frame times for --smooth: a CSV with image and timestamp columns (a labels "
        "file); default: the files' modification times",
    )
    return parser


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    args = build_parser(prog).parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return _run(args, prog)
    except ResumeMismatchError as error:
        redo = (
            "resume it with the --smooth and --times it was written with, or"
            if not error.fused
            else "resume it without --smooth, or"
        )
        print(f"{prog}: {error}: {redo} rerun without --resume to write it anew", file=sys.stderr)
        return 2
    except (UsageError, OutputError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of stdout went away (`siwnet-infer dir | head`): stop at once, in one line.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print(
            f"{prog}: stdout was closed by its reader, so the run stopped there; "
            "give a result file with -o FILE to keep every row",
            file=sys.stderr,
        )
        return 128 + signal.SIGPIPE


def _run(args: argparse.Namespace, prog: str) -> int:
    """Check the arguments, run the folder, and turn its summary into messages and the exit code."""
    _check_arguments(args)
    # A frame per core, each on one thread, beats frames handed to a multi-threaded model
    # (benchmarks/README.md, siwnet-infer throughput).
    cores = usable_cores()
    workers = args.workers or cores
    threads = args.threads or max(1, cores // workers)
    fmt = _output_format(args)
    bags = _bags(args, fmt)
    found = _inputs(args) if bags is None else Inputs([item for bag in bags for item in bag.items])
    inputs, smooth, drive = _smoothing(args, found.items, prog, bags)
    if args.skip_self_test:
        options.say_self_test_skipped(prog)
    estimator = open_estimator(
        args.model,
        args.int8,
        args.calib,
        args.provider,
        threads,
        args.decode,
        args.max_pixels,
        self_test=not args.skip_self_test,
        trust=options.trust_policy(args.trusted_key),
    )
    source = None if bags is None else _bag_frames(bags, estimator)
    if args.render is not None:
        try:
            args.render.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise UsageError(f"cannot create the render folder {args.render}: {error.strerror}") from None
    show_progress = sys.stderr.isatty() if args.progress is None else args.progress
    summary = run_folder(
        estimator,
        inputs,
        args.output,
        fmt,
        resume=args.resume,
        render_dir=args.render,
        batch_size=args.batch,
        workers=workers,
        progress=show_progress,
        warn=lambda line: print(f"{prog}: {line}", file=sys.stderr),
        smooth=smooth and smooth(estimator),
        frame_timeout=args.frame_timeout or None,
        drive=drive,
        source=source,
        writer=_mcap_writer(args, fmt, inputs, source, estimator),
    )
    return _report(summary, found, args.quiet, prog, smoothed=args.smooth is not None)


def _check_arguments(args: argparse.Namespace) -> None:
    if not args.paths:
        raise UsageError("no inputs: give image files or folders (see --help)")
    if args.output is None and sys.stdout is None:  # started with stdout closed (`>&-`)
        raise UsageError("stdout is closed, so the results have nowhere to go: give a result file with -o FILE")
    missing = [p for p in args.paths if not os.path.lexists(p)]
    if missing:
        raise UsageError(f"no such file or folder: {missing[0]}")
    options.check_counts(threads=args.threads, workers=args.workers, batch=args.batch, max_pixels=args.max_pixels)
    if not (math.isfinite(args.frame_timeout) and args.frame_timeout >= 0):
        raise UsageError(f"--frame-timeout must be a number of seconds >= 0 (0: no limit), not {args.frame_timeout}")
    if args.resume and args.output is None:
        raise UsageError("--resume needs the output file of the earlier run: -o FILE")


def _output_format(args: argparse.Namespace) -> str:
    if ros_options.is_mcap_output(args.output, args.format):
        return "mcap"
    if args.with_images:
        raise UsageError("--with-images goes with an MCAP output: -o FILE.mcap")
    try:
        return args.format or (results.output_format(args.output) if args.output else "csv")
    except ValueError as error:
        raise UsageError(str(error)) from None


def _bags(args: argparse.Namespace, fmt: str) -> list | None:
    """The bags among the inputs, opened (None when the inputs are image files), and the MCAP checks."""
    if fmt == "mcap":
        ros_options.require_extra("mcap", "an MCAP output")
        ros_options.check_out_topic(args.out_topic)
        if args.output is None:
            raise UsageError("an MCAP output needs a file: -o FILE.mcap")
        if args.resume:
            raise UsageError("--resume works with CSV and JSONL results; an MCAP file is written whole")
    paths = ros_options.bag_paths(args.paths)
    if not paths:
        if args.topic is not None:
            raise UsageError("--topic is for bags; the inputs are image files")
        return None
    return ros_options.open_bags(paths, args.topic)


def _bag_frames(bags: list, estimator: FrictionEstimator):
    from siwnet.ros.bags import BagFrames

    calibration = estimator.calibration
    size = None if calibration is None else (calibration.image_width, calibration.image_height)
    return BagFrames(bags, estimator.max_pixels, size)


def _mcap_writer(args: argparse.Namespace, fmt: str, inputs: list, source, estimator: FrictionEstimator):
    """The MCAP writer of an .mcap output (None for CSV and JSONL)."""
    if fmt != "mcap":
        return None
    from siwnet.ros.mcap_output import McapFile, McapResultWriter, file_stamps

    stamps = source.stamps() if source is not None else file_stamps(inputs)
    image_topic = ros_options.image_topic(args.out_topic) if args.with_images else None
    mcap = McapFile(
        args.output,
        args.out_topic,
        image_topic,
        inputs=args.paths,
        metadata=None if estimator.self_tested else {"self_test": "skipped"},
        tracks=None if estimator.tracks is None else estimator.tracks.names,
    )
    return McapResultWriter(mcap, stamps, estimator.contract.interval_level)


def _inputs(args: argparse.Namespace) -> Inputs:
    found = find_inputs(args.paths, args.recursive)
    if not found.items:
        raise UsageError(
            f"no images ({', '.join(IMAGE_SUFFIXES)}) in {', '.join(args.paths)}"
            + ("" if args.recursive else " (use --recursive for sub-folders)")
        )
    return found


def _report(summary: RunSummary, found: Inputs, quiet: bool, prog: str, smoothed: bool = False) -> int:
    """The run's outcome on stderr, and its exit code (see the module docstring)."""
    if summary.model_stuck is not None:
        print(
            f"{prog}: {summary.model_stuck}; stopped after {summary.done} of {summary.total} rows, every row "
            "written is complete: check the model, then rerun with --resume",
            file=sys.stderr,
        )
        # The stuck run holds a worker thread that cannot be joined: leave without waiting for it.
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
        os._exit(2)
    if summary.stopped_by is not None:
        print(
            f"{prog}: stopped by signal {summary.stopped_by} after {summary.done} of {summary.total} rows; "
            f"every row written is complete: rerun with --resume to finish"
            + (" (with the same --smooth and --times)" if smoothed else ""),
            file=sys.stderr,
        )
        return 128 + summary.stopped_by
    if summary.write_error is not None:
        print(
            f"{prog}: {summary.write_error}; the rows written so far are complete (--resume continues)", file=sys.stderr
        )
        return 2
    if not quiet:
        skipped = found.describe_skipped()
        print(f"{prog}: {summary.describe()}" + (f"; {skipped}" if skipped else ""), file=sys.stderr)
    if decoder_warning():  # frames were decoded without the strict JPEG check: said even with --quiet
        print(f"{prog}: warning: {decoder_warning()}", file=sys.stderr)
    return 1 if summary.failed else 0


def _smoothing(args: argparse.Namespace, inputs: list[tuple[str, Path]], prog: str, bags: list | None = None):
    """--smooth: the inputs in time order, a factory of the per-frame fusion and the drive's order
    for --resume (or the inputs, None, None). A bag's frames are taken at their header stamps, in
    bag order."""
    if args.smooth is None:
        if args.times is not None:
            raise UsageError("--times goes with --smooth SECONDS")
        return inputs, None, None
    if not 0 < args.smooth < float("inf"):
        raise UsageError(f"--smooth {args.smooth:g}: expected a positive number of seconds")
    if bags is not None:
        if args.times is not None:
            raise UsageError("--times is for image files: a bag's frames are taken at their header stamps")
        times = {name: frame.stamp_ns / 1e9 for name, frame in inputs}
        ordered = inputs
    else:
        try:
            times = frame_times(inputs, args.times)
        except FrameTimesError as error:
            raise UsageError(str(error)) from None
        missing = unlisted(times) if args.times is not None else []
        if missing:
            print(
                f"{prog}: warning: {len(missing)} of {len(inputs)} inputs are not in the times file {args.times} "
                f"(e.g. {escape_text(missing[0])}); they are written unfused, after the others",
                file=sys.stderr,
            )
        ordered = time_order(inputs, times)
    order = [name for name, _ in ordered]

    def factory(estimator: FrictionEstimator):
        fuse = DriveFilter(
            args.smooth,
            level=estimator.contract.interval_level,
            grip_from_friction=estimator.contract.grip_from_friction,
        )
        return lambda name, estimate: fuse.update(estimate, times[name])

    return ordered, factory, DriveResume(order, times, args.smooth)


if __name__ == "__main__":
    raise SystemExit(main())
