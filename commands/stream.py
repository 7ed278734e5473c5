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

from siwnet.commands import options, ros_options
from siwnet.commands.model_choice import open_estimator
from siwnet.commands.options import UsageError
from siwnet.commands.stream_outputs import add_vehicle_outputs, someip_output
from siwnet.regular_files import OutputError
from siwnet.stream.can_output import CanOutput
from siwnet.stream.capture import Backoff
from siwnet.stream.csv_records import CsvRecordOutput, is_csv_output
from siwnet.stream.health import HealthPolicy
from siwnet.stream.loop import StreamOptions, run_stream
from siwnet.stream.records import JsonLinesOutput, UdpOutput, parse_host_port
from siwnet.stream.signals import run_until_stopped, stop_signals_blocked
from siwnet.stream.sources import SourceError, open_source

PROG = "siwnet-stream"


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Estimate road friction from a live camera: the newest frame whenever the model is free.",
        epilog="Exit codes: 0 stopped, 1 the capture failed, 2 could not start. Records: docs/stream.md.",
    )
    parser.add_argument(
        "source",
        metavar="SOURCE",
        help="a video file, a V4L2 device (/dev/video0 or 0), a stream URL (http MJPEG, rtsp), "
        "a folder a recorder writes frames into, or a ROS bag (.bag, .mcap, .db3, a bag folder)",
    )
    options.add_model(parser)
    options.add_calibration(parser)
    options.add_trust(parser)
    options.add_session(parser)
    parser.add_argument(
        "--rate", type=float, metavar="HZ", help="at most this many estimates per second (the cores idle in between)"
    )
    options.add_output(
        parser,
        help="JSON lines file, appended to (default: stdout); FILE.csv: the same records "
        "as CSV rows; FILE.mcap: RoadFriction messages in MCAP (docs/ros.md)",
        old_spelling="--out",
    )
    parser.add_argument("--udp", metavar="HOST:PORT", help="also send each record as one UDP datagram")
    parser.add_argument(
        "--can",
        metavar="CHANNEL",
        help="also send each record as a CAN frame (stream/siwnet.dbc; needs the [can] extra)",
    )
    parser.add_argument(
        "--can-interface",
        default="socketcan",
        metavar="NAME",
        help="python-can interface for --can (default socketcan)",
    )
    parser.add_argument(
        "--http",
        metavar="HOST:PORT",
        help="also serve a live page (frame, numbers, plot) and "
        "its JSON API, e.g. 127.0.0.1:8080; another address needs --token-file",
    )
    options.add_token_file(parser)
    parser.add_argument("--realtime", action="store_true", help="pace a video file at its own fps, as a camera would")
    parser.add_argument(
        "--every-frame", action="store_true", help="estimate every frame of a video file instead of the newest one"
    )
    parser.add_argument(
        "--max-frame-age",
        type=float,
        default=500.0,
        metavar="MS",
        help="a result whose frame is older than this is marked late (default 500)",
    )
    parser.add_argument(
        "--stale-after",
        type=float,
        default=1.0,
        metavar="S",
        help="no frame for this long: a stale record, repeated, while reconnecting (default 1)",
    )
    parser.add_argument(
        "--frozen-after",
        type=float,
        default=1.0,
        metavar="S",
        help="the same frame (same bytes or pixels) for longer than this: stale records, camera frozen (default 1)",
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=0.25,
        metavar="S",
        help="a watch folder's file is read once unchanged this long (default 0.25)",
    )
    parser.add_argument("--duration", type=float, metavar="S", help="stop after this many seconds")
    parser.add_argument(
        "--smooth",
        type=float,
        metavar="SECONDS",
        help="fuse each estimate with those of the last SECONDS (docs/uncertainty.md#fusion-along-a-drive)",
    )
    options.add_decode(parser)
    parser.add_argument("-q", "--quiet", action="store_true", help="no summary on stderr")
    ros_options.add_topics(parser, with_images=False)
    add_vehicle_outputs(parser)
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
    for name, value in (
        ("--rate", args.rate),
        ("--max-frame-age", args.max_frame_age),
        ("--stale-after", args.stale_after),
        ("--frozen-after", args.frozen_after),
        ("--duration", args.duration),
    ):
        if value is not None and not value > 0:
            raise UsageError(f"{name} must be more than 0, not {value:g}")
    if args.smooth is not None and not 0 < args.smooth < float("inf"):
        raise UsageError(f"--smooth {args.smooth:g}: expected a positive number of seconds")
    options.check_counts(threads=args.threads, max_pixels=args.max_pixels)
    if args.settle < 0:
        raise UsageError(f"--settle must be 0 or more, not {args.settle:g}")


def _open_source(args: argparse.Namespace, estimator):
    from siwnet.ros.bags import is_bag

    calibration = estimator.calibration
    size = None if calibration is None else (calibration.image_width, calibration.image_height)
    if args.source.startswith("ros2:"):
        if args.topic is not None:
            raise UsageError("--topic is for a bag source; a ROS 2 source names its topic: ros2:TOPIC")
        return ros_options.dds_source(args.source[len("ros2:") :], estimator.max_pixels, size)
    if not is_bag(args.source):
        if args.topic is not None:
            raise UsageError("--topic is for a bag source")
        read_timeout = max(args.stale_after, 0.5)
        # --duration bounds the start too: a camera that sends its headers slowly cannot hold it.
        connect = None if args.duration is None else min(2 * read_timeout, args.duration)
        return open_source(args.source, read_timeout_s=read_timeout, settle_s=args.settle, connect_timeout_s=connect)
    from siwnet.ros.bag_source import BagSource

    bag = ros_options.open_bag(args.source, args.topic)
    return BagSource(bag, estimator.max_pixels, size)


def _can_output(args: argparse.Namespace, estimator) -> CanOutput:
    tracks = estimator.tracks is not None  # SIWNET_FRICTION_TRACKS only in a run that reports tracks
    if tracks and args.can_tracks_data_id == args.can_data_id:
        raise UsageError(
            f"--can-data-id and --can-tracks-data-id are both {args.can_data_id:#06x}: give each message its own"
        )
    return CanOutput(args.can, args.can_interface, args.can_data_id, tracks, args.can_tracks_data_id)


def _mcap_output(args: argparse.Namespace, estimator, source):
    from siwnet.ros.mcap_output import McapFile, McapRecordOutput

    inputs = [args.source] if os.path.exists(args.source) else []
    mcap = McapFile(
        args.output,
        args.out_topic,
        inputs=inputs,
        replace=False,
        metadata=None if estimator.self_tested else {"self_test": "skipped"},
        tracks=None if estimator.tracks is None else estimator.tracks.names,
    )
    return McapRecordOutput(mcap, estimator.contract.interval_level, getattr(source, "stamps", None))


def _run(args: argparse.Namespace, prog: str) -> int:
    _check_arguments(args)
    threads = options.threads_or_cores(args.threads)
    if args.skip_self_test:
        options.say_self_test_skipped(prog)
    token = _page_token(args)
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
    mcap = ros_options.is_mcap_output(args.output, None)
    if mcap:
        ros_options.require_extra("mcap", "an MCAP output")
        ros_options.check_out_topic(args.out_topic)
    outputs = []
    try:
        if is_csv_output(args.output):
            outputs.append(
                CsvRecordOutput(args.output, self_test_skipped=args.skip_self_test, tracks=estimator.tracks is not None)
            )
        elif not mcap:
            outputs.append(JsonLinesOutput(None if args.output in (None, Path("-")) else args.output))
        if args.udp:
            try:
                outputs.append(UdpOutput(args.udp))
            except ValueError as error:
                raise UsageError(f"--udp {error}") from None
        if args.can:
            outputs.append(_can_output(args, estimator))
        if (someip := someip_output(args, estimator.tracks is not None)) is not None:
            outputs.append(someip)
        if args.ros2:
            ros_options.require_extra("dds", "--ros2")
        source = _open_source(args, estimator)
        try:
            if mcap:
                outputs.append(_mcap_output(args, estimator, source))
            if args.ros2:
                outputs.append(ros_options.dds_output(args.ros2, estimator, source))
        except BaseException:
            source.close()
            raise
        if (args.realtime or args.every_frame) and not getattr(source, "finite", False):
            source.close()
            flag = "--realtime" if args.realtime else "--every-frame"
            raise UsageError(f"{flag} is for video files; {args.source} is live and always gives its newest frame")
        settings = StreamOptions(
            rate_hz=args.rate,
            every_frame=args.every_frame,
            realtime=args.realtime,
            duration_s=args.duration,
            smooth_s=args.smooth,
            frozen_after_s=args.frozen_after,
            policy=HealthPolicy(args.max_frame_age / 1000.0, args.stale_after),
            backoff=Backoff(maximum_s=max(5.0, args.stale_after)),
        )
        stop = threading.Event()
        watch, page = (
            _open_page(args.http, estimator, prog, args.quiet, token, args.token_file) if args.http else (None, None)
        )
        try:
            summary, stopped_by = run_until_stopped(
                lambda: run_stream(estimator, source, outputs, settings, stop, watch),
                stop,
                hangup=lambda: _say(
                    f"{prog}: SIGHUP: nothing to reload (the settings are read at the start), so "
                    "the stream goes on; restart it to change them"
                ),
            )
        finally:
            if page is not None:
                page.stop()
                watch.close()
    finally:
        for output in outputs:
            output.close()
    if not args.quiet:
        ending = f"stopped by {signal.Signals(stopped_by).name}; " if stopped_by else ""
        print(f"{prog}: {ending}{summary.describe()}", file=sys.stderr)
        for output in outputs:
            if getattr(output, "failures", 0):
                print(
                    f"{prog}: {output.failures} records could not be sent by {type(output).__name__}", file=sys.stderr
                )
    if summary.capture_failure:
        print(f"{prog}: {summary.capture_failure}", file=sys.stderr)
        return 1
    return 0


def _page_token(args: argparse.Namespace) -> str | None:
    """The live page's token (--token-file), checked before anything starts; required off loopback."""
    if args.http is None:
        if args.token_file is not None:
            raise UsageError("--token-file goes with --http HOST:PORT")
        return None
    try:
        host, _ = parse_host_port(args.http)
    except ValueError as error:
        raise UsageError(f"--http {error}") from None
    return options.page_token(args.token_file, host, "--http")


def _open_page(
    address: str, estimator, prog: str, quiet: bool, token: str | None = None, token_file: Path | None = None
):
    from siwnet.web.page_access import PageAccess, login_link, page_lines
    from siwnet.web.stream_server import stream_server
    from siwnet.web.stream_watch import StreamWatch

    try:
        host, port = parse_host_port(address)
    except ValueError as error:
        raise UsageError(f"--http {error}") from None
    watch = StreamWatch(estimator)
    access = None if token is None else PageAccess(token)
    try:
        page = stream_server(watch, host, port, access).start()
    except OSError as error:
        raise UsageError(f"--http {address}: cannot listen there: {error.strerror or error}") from None
    if access is not None:
        # Said even with --quiet: the warning and the way in are not a summary.
        access.announce = lambda code: _say(f"{prog}: live page: next one-time login link {login_link(page.url, code)}")
        for line in page_lines(page.url, host, token_file, access, "live page"):
            _say(f"{prog}: {line}")
    if not quiet:
        print(f"{prog}: live page on {page.url}", file=sys.stderr, flush=True)
    return watch, page


def _say(line: str) -> None:
    """A line on stderr that may be gone (a closed terminal sends SIGHUP): the stream goes on anyway."""
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    raise SystemExit(main())
