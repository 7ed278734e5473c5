"""`siwnet-infer`: friction with its interval for image files and folders.

    siwnet-infer frames/ --calib camera.yaml -o results.csv

One row per input (README: Inference), in sorted order, flushed as written. Bad
inputs get a row with status `error` and never stop the run. Exit codes: 0 all
inputs ok, 1 some failed, 2 nothing could run (bad model, calibration or arguments).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from pathlib import Path

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
PROG = "siwnet-infer"


class _Stopped(BaseException):
    """Raised in the main loop by SIGTERM/SIGINT, so that the run ends between two rows.

    A BaseException, like KeyboardInterrupt: the per-frame `except Exception` handlers
    must not turn a stop request into an error row."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Estimate road friction (with a 90% interval) for camera frames: image files or folders.",
        epilog="Exit codes: 0 all inputs ok, 1 some inputs failed, 2 nothing could run.",
    )
    parser.add_argument("paths", nargs="*", metavar="PATH", help="image files (.jpg, .jpeg, .png) or folders of them")
    model = parser.add_mutually_exclusive_group()
    model.add_argument("--model", type=Path, help="ONNX model (default: the bundled demo model)")
    model.add_argument("--int8", action="store_true", help="the bundled int8 demo model (faster on CPU)")
    parser.add_argument("--calib", type=Path, help="camera calibration file (default: the bundled camera)")
    parser.add_argument("-o", "--output", type=Path, help="results.csv or results.jsonl (default: CSV on stdout)")
    parser.add_argument("--format", choices=("csv", "jsonl"), help="output format (default: from the -o extension)")
    parser.add_argument("-r", "--recursive", action="store_true", help="descend into sub-folders")
    parser.add_argument("--resume", action="store_true", help="skip inputs that already have an ok row in -o")
    parser.add_argument("--render", type=Path, metavar="DIR", help="write an annotated picture per frame to DIR")
    parser.add_argument("--provider", default="cpu", help="execution provider: cpu (default), openvino, or any "
                        "provider name this onnxruntime offers")
    parser.add_argument("--workers", type=int, default=None,
                        help="frames run in parallel, each wholly on one thread (default: one per usable core)")
    parser.add_argument("--threads", type=int, default=None,
                        help="onnxruntime intra-op threads per model run (default: usable cores / workers, "
                        "at least 1)")
    parser.add_argument("--batch", type=int, default=1, help="frames per model run (default 1)")
    parser.add_argument("--decode", choices=("auto", "full"), default="auto",
                        help="auto: decode JPEGs at reduced size where the calibration allows it (default)")
    parser.add_argument("--max-pixels", type=int, default=None, help="refuse frames larger than this (default 40e6)")
    progress = parser.add_mutually_exclusive_group()
    progress.add_argument("--progress", dest="progress", action="store_true", default=None,
                          help="show a progress bar on stderr (default: when stderr is a terminal)")
    progress.add_argument("--no-progress", dest="progress", action="store_false")
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr")
    return parser


def collect_inputs(paths: list[str], recursive: bool) -> list[tuple[str, Path]]:
    """(name, path) for every input, sorted by name, without duplicates.

    Folder entries are picked by extension only, whatever they are, so that a
    directory or a non-image named like an image gets its own error row.
    """
    found: dict[str, Path] = {}
    for argument in paths:
        path = Path(argument)
        if path.is_dir() and not path.suffix.lower() in IMAGE_SUFFIXES:
            for entry in _walk(path, recursive):
                found.setdefault(str(entry), entry)
        else:
            found.setdefault(str(path), path)
    return sorted(found.items())


def _walk(folder: Path, recursive: bool):
    try:
        entries = sorted(os.scandir(folder), key=lambda e: e.name)
    except OSError:
        return
    for entry in entries:
        path = folder / entry.name
        if entry.name.lower().endswith(IMAGE_SUFFIXES):
            yield path
        elif recursive and entry.is_dir(follow_symlinks=False):
            yield from _walk(path, recursive)


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    args = build_parser(prog).parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return _run(args, prog)
    except _Setup as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of stdout went away (`siwnet-infer dir | head`): stop quietly, as other tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE


class _Setup(Exception):
    """Anything that keeps the run from starting: reported in one line, exit code 2."""


def _run(args, prog: str) -> int:
    from siwnet.runtime import results

    if not args.paths:
        raise _Setup("no inputs: give image files or folders (see --help)")
    missing = [p for p in args.paths if not os.path.lexists(p)]
    if missing:
        raise _Setup(f"no such file or folder: {missing[0]}")
    for name, value in (("--threads", args.threads), ("--workers", args.workers), ("--batch", args.batch)):
        if value is not None and value < 1:
            raise _Setup(f"{name} must be at least 1, not {value}")
    # A frame per core, each on one thread, beats frames handed to a multi-threaded model
    # (README, Inference: Performance).
    from siwnet.runtime.machine import usable_cores

    cores = usable_cores()
    args.workers = args.workers or cores
    args.threads = args.threads or max(1, cores // args.workers)
    if args.resume and args.output is None:
        raise _Setup("--resume needs the output file of the earlier run: -o FILE")
    try:
        fmt = args.format or (results.output_format(args.output) if args.output else "csv")
    except ValueError as error:
        raise _Setup(str(error)) from None

    inputs = collect_inputs(args.paths, args.recursive)
    if not inputs:
        raise _Setup(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {', '.join(args.paths)}"
                     + ("" if args.recursive else " (use --recursive for sub-folders)"))
    estimator = _open_estimator(args)
    if args.render is not None:
        try:
            args.render.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise _Setup(f"cannot create the render folder {args.render}: {error.strerror}") from None

    done: set[str] = set()
    try:
        if args.output is not None:
            args.output.parent.mkdir(parents=True, exist_ok=True)
        if args.resume:
            done = results.keep_ok_rows(args.output, fmt)
        writer = results.ResultWriter(args.output, fmt, append=args.resume)
    except BrokenPipeError:
        raise
    except OSError as error:
        raise _Setup(f"cannot write the output {args.output or 'stdout'}: {error.strerror or error}") from None
    todo = [item for item in inputs if item[0] not in done]

    show_progress = sys.stderr.isatty() if args.progress is None else args.progress
    summary = _Summary(len(todo), show_progress)
    previous = {sig: signal.signal(sig, _raise_stopped) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        with writer:
            _write_all(estimator, todo, writer, summary, args)
    except _Stopped as stop:
        summary.finish()
        print(f"{prog}: stopped by signal {stop.signum} after {summary.ok + summary.failed} of {len(todo)} rows; "
              f"every row written is complete: rerun with --resume to finish", file=sys.stderr)
        return 128 + stop.signum
    except BrokenPipeError:
        raise
    except OSError as error:
        summary.finish()
        print(f"{prog}: cannot write the output {args.output or 'stdout'}: {error.strerror or error}; "
              f"the rows written so far are complete (--resume continues)", file=sys.stderr)
        return 2
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if args.resume and done and args.output is not None:
        results.sort_rows(args.output, fmt, [name for name, _ in inputs])
    summary.finish()
    if not args.quiet:
        print(f"{prog}: {summary.describe(len(done))}", file=sys.stderr)
    return 1 if summary.failed else 0


def _raise_stopped(signum, frame):
    raise _Stopped(signum)


def _open_estimator(args):
    from siwnet.calibration.calibration_file import CalibrationError
    from siwnet.cameras import DEFAULT_CAMERA
    from siwnet.models import DEFAULT_INT8_MODEL, DEFAULT_MODEL
    from siwnet.runtime.estimator import CalibrationMismatchError, FrictionEstimator
    from siwnet.runtime.frames import DEFAULT_MAX_PIXELS
    from siwnet.runtime.model_contract import ModelContractError
    from siwnet.runtime.session import ProviderError, SessionSettings

    model = args.model or Path(DEFAULT_INT8_MODEL if args.int8 else DEFAULT_MODEL)
    if args.model is None and not model.is_file():
        which = "int8 model" if args.int8 else "default model"
        raise _Setup(f"the bundled {which} {model} is not installed; give a model with --model FILE")
    calibration = args.calib or Path(DEFAULT_CAMERA)
    if args.calib is None and not calibration.is_file():
        raise _Setup(f"the bundled default camera {calibration} is not installed; give one with --calib FILE")
    try:
        return FrictionEstimator(
            model, calibration, provider=args.provider,
            settings=SessionSettings(intra_op_threads=args.threads),
            reduced_decode=args.decode == "auto",
            max_pixels=args.max_pixels or DEFAULT_MAX_PIXELS,
        )
    except (ModelContractError, CalibrationError, CalibrationMismatchError, ProviderError) as error:
        raise _Setup(str(error)) from None


def _write_all(estimator, todo, writer, summary, args) -> None:
    from siwnet.runtime.pipeline import run_pipeline
    from siwnet.runtime.results import ResultRow

    render = args.render is not None
    for result in run_pipeline(estimator, todo, batch_size=args.batch, workers=args.workers, keep_frames=render):
        if result.ok:
            writer.write(ResultRow.ok(result.image, result.estimate))
            if render:
                _render(estimator, result, args.render)
        else:
            writer.write(ResultRow.failed(result.image, result.error))
        summary.add(result)


def _render(estimator, result, folder: Path) -> None:
    from siwnet.runtime.render import render_estimate, write_render

    calibration = estimator.calibration
    factor = calibration.image_width / result.frame.shape[1]
    roi = calibration.roi_image_points
    if factor != 1:
        roi = calibration.scaled(round(factor)).roi_image_points
    picture = render_estimate(result.frame, roi, result.bev, result.estimate, estimator.contract.interval_level)
    try:
        write_render(folder, result.image, picture)
    except OSError as error:
        print(f"{PROG}: could not write the render of {result.image}: {error}", file=sys.stderr)


class _Summary:
    """Counts, throughput and latency of a run; the progress bar when asked for."""

    def __init__(self, total: int, show_progress: bool):
        self.total, self.show_progress = total, show_progress
        self.ok = self.failed = 0
        self.start = time.perf_counter()
        self.latency = LatencyHistogram()
        self._last_draw = 0.0

    def add(self, result) -> None:
        if result.ok:
            self.ok += 1
            self.latency.add(result.prepare_seconds + result.infer_seconds)
        else:
            self.failed += 1
        if self.show_progress:
            now = time.perf_counter()
            if now - self._last_draw > 0.1 or self.ok + self.failed == self.total:
                self._last_draw = now
                self._draw(now)

    def _draw(self, now: float) -> None:
        done = self.ok + self.failed
        width = 30
        filled = int(width * done / max(self.total, 1))
        rate = done / max(now - self.start, 1e-9)
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{self.total}  {rate:5.1f} frames/s"
                         f"  {self.failed} failed ")
        sys.stderr.flush()

    def finish(self) -> None:
        if self.show_progress:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.show_progress = False

    def describe(self, skipped: int) -> str:
        elapsed = time.perf_counter() - self.start
        done = self.ok + self.failed
        text = f"{self.ok} ok, {self.failed} failed"
        if skipped:
            text += f", {skipped} already done (--resume)"
        text += f"; {done / max(elapsed, 1e-9):.1f} frames/s"
        if self.ok:
            text += f", median latency {self.latency.median() * 1000:.1f} ms per frame"
        return text


class LatencyHistogram:
    """Median of many latencies in fixed memory: bins 0.1% wide on a log scale.

    From 10 us to about 3.6 hours in 21,000 bins, so a slow board is not cut off and a
    run of a million frames keeps no list of them.
    """

    SMALLEST_S = 1e-5
    GROWTH = 1.001
    BINS = 21_000

    def __init__(self):
        self.counts = [0] * self.BINS
        self.total = 0

    def add(self, seconds: float) -> None:
        ratio = max(seconds, self.SMALLEST_S) / self.SMALLEST_S
        self.counts[min(int(math.log(ratio, self.GROWTH)), self.BINS - 1)] += 1
        self.total += 1

    def median(self) -> float:
        """Seconds, within 0.05% (the middle of the middle value's bin); NaN when empty."""
        if not self.total:
            return float("nan")
        middle, seen = (self.total + 1) // 2, 0
        for index, count in enumerate(self.counts):
            seen += count
            if seen >= middle:
                break
        return self.SMALLEST_S * self.GROWTH ** (index + 0.5)


if __name__ == "__main__":
    raise SystemExit(main())
