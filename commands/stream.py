"""`siwnet-stream`: friction from a live camera, one record per estimate, at a bounded frame age.

    siwnet-stream http://camera.local/stream --rate 10 --udp 192.168.1.20:5005

Records (docs/stream.md) go as JSON lines to stdout or --out, and to --udp and --can.
Exit codes: 0 when stopped (SIGTERM/SIGINT, --duration, the end of a video file), 1 when the
capture failed unexpectedly, 2 when nothing could start (bad argument, model, calibration,
source or output) or the record file could not be written.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

from siwnet.commands import options
from siwnet.commands.model_choice import open_estimator
from siwnet.commands.options import UsageError
from siwnet.regular_files import OutputError
from siwnet.stream.can_output import CanOutput
from siwnet.stream.capture import Backoff
from siwnet.stream.health import HealthPolicy
from siwnet.stream.loop import StreamOptions, run_stream
from siwnet.stream.records import JsonLinesOutput, UdpOutput
from siwnet.stream.signals import run_until_stopped, stop_signals_blocked
from siwnet.stream.sources import SourceError, open_source

PROG = "siwnet-stream"


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Estimate road friction from a live camera: the newest frame whenever the model is free.",
        epilog="Exit codes: 0 stopped, 1 the capture failed, 2 could not start. Records: docs/stream.md.",
    )
    parser.add_argument("source", metavar="SOURCE",
                        help="a video file, a V4L2 device (/dev/video0 or 0), a stream URL (http MJPEG, rtsp), "
                        "or a folder a recorder writes frames into")
    options.add_model(parser)
    options.add_calibration(parser)
    options.add_session(parser)
    parser.add_argument("--rate", type=float, metavar="HZ", help="at most this many estimates per second "
                        "(the cores idle in between)")
    options.add_output(parser, help="JSON lines file, appended to (default: stdout)", old_spelling="--out")
    parser.add_argument("--udp", metavar="HOST:PORT", help="also send each record as one UDP datagram")
    parser.add_argument("--can", metavar="CHANNEL", help="also send each record as a CAN frame (stream/siwnet.dbc; "
                        "needs the [can] extra)")
    parser.add_argument("--can-interface", default="socketcan", metavar="NAME",
                        help="python-can interface for --can (default socketcan)")
    parser.add_argument("--realtime", action="store_true", help="pace a video file at its own fps, as a camera would")
    parser.add_argument("--every-frame", action="store_true",
                        help="estimate every frame of a video file instead of the newest one")
    parser.add_argument("--max-frame-age", type=float, default=500.0, metavar="MS",
                        help="a result whose frame is older than this is marked late (default 500)")
    parser.add_argument("--stale-after", type=float, default=1.0, metavar="S",
                        help="no frame for this long: a stale record, repeated, while reconnecting (default 1)")
    parser.add_argument("--frozen-after", type=float, default=1.0, metavar="S",
                        help="the same frame (same bytes or pixels) for longer than this: stale records, camera "
                             "frozen (default 1)")
    parser.add_argument("--settle", type=float, default=0.25, metavar="S",
                        help="a watch folder's file is read once unchanged this long (default 0.25)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after this many seconds")
    parser.add_argument("--smooth", type=float, metavar="SECONDS",
                        help="fuse each estimate with those of the last SECONDS (docs/uncertainty.md#fusion-along-a-drive)")
    options.add_decode(parser)
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr")
    return parser


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    args = build_parser(prog).parse_args(sys.argv[1:] if argv is None else argv)
    # Before any thread exists (onnxruntime starts its own), so that every thread inherits the mask.
    with stop_signals_blocked():
        try:
            return _run(args, prog)
        except (UsageError, SourceError, OutputError) as error:
            print(f"{prog}: {error}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            # The reader of stdout went away (`siwnet-stream ... | head`): stop quietly.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 128 + signal.SIGPIPE


def _check_arguments(args: argparse.Namespace) -> None:
    for name, value in (("--rate", args.rate), ("--max-frame-age", args.max_frame_age),
                        ("--stale-after", args.stale_after), ("--frozen-after", args.frozen_after),
                        ("--duration", args.duration)):
        if value is not None and not value > 0:
            raise UsageError(f"{name} must be more than 0, not {value:g}")
    if args.smooth is not None and not 0 < args.smooth < float("inf"):
        raise UsageError(f"--smooth {args.smooth:g}: expected a positive number of seconds")
    options.check_counts(threads=args.threads, max_pixels=args.max_pixels)
    if args.settle < 0:
        raise UsageError(f"--settle must be 0 or more, not {args.settle:g}")


def _run(args: argparse.Namespace, prog: str) -> int:
    _check_arguments(args)
    threads = options.threads_or_cores(args.threads)
    estimator = open_estimator(args.model, args.int8, args.calib, args.provider, threads, args.decode, args.max_pixels)
    outputs = []
    try:
        outputs.append(JsonLinesOutput(None if args.output in (None, Path("-")) else args.output))
        if args.udp:
            try:
                outputs.append(UdpOutput(args.udp))
            except ValueError as error:
                raise UsageError(f"--udp {error}") from None
        if args.can:
            outputs.append(CanOutput(args.can, args.can_interface))
        source = open_source(args.source, read_timeout_s=max(args.stale_after, 0.5), settle_s=args.settle)
        if (args.realtime or args.every_frame) and not getattr(source, "finite", False):
            source.close()
            flag = "--realtime" if args.realtime else "--every-frame"
            raise UsageError(f"{flag} is for video files; {args.source} is live and always gives its newest frame")
        settings = StreamOptions(rate_hz=args.rate, every_frame=args.every_frame, realtime=args.realtime,
                                duration_s=args.duration, smooth_s=args.smooth, frozen_after_s=args.frozen_after,
                                policy=HealthPolicy(args.max_frame_age / 1000.0, args.stale_after),
                                backoff=Backoff(maximum_s=max(5.0, args.stale_after)))
        stop = threading.Event()
        summary, stopped_by = run_until_stopped(lambda: run_stream(estimator, source, outputs, settings, stop), stop)
    finally:
        for output in outputs:
            output.close()
    if not args.quiet:
        ending = f"stopped by {signal.Signals(stopped_by).name}; " if stopped_by else ""
        print(f"{prog}: {ending}{summary.describe()}", file=sys.stderr)
        for output in outputs:
            if getattr(output, "failures", 0):
                print(f"{prog}: {output.failures} records could not be sent by {type(output).__name__}",
                      file=sys.stderr)
    if summary.capture_failure:
        print(f"{prog}: {summary.capture_failure}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
