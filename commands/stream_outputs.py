"""siwnet-stream's options for the vehicle network outputs beyond --udp and --can (the E2E data
ID of the CAN frames, SOME/IP) and the SOME/IP output they describe."""

from __future__ import annotations

import argparse

from siwnet.commands.options import UsageError
from siwnet.stream.can_output import DEFAULT_DATA_ID, DEFAULT_TRACKS_DATA_ID, check_data_id
from siwnet.stream.someip_output import DEFAULT_DAEMON_SOCKET, SomeIpIds, SomeIpOutput, check_id


def add_vehicle_outputs(parser: argparse.ArgumentParser) -> None:
    """Options of the vehicle network outputs beyond --udp and --can: E2E protection, SOME/IP."""
    parser.add_argument(
        "--can-data-id",
        type=_data_id,
        default=DEFAULT_DATA_ID,
        metavar="ID",
        help="AUTOSAR E2E Profile 1 data ID of the --can frames, e.g. 0x3A0 "
        f"(default {DEFAULT_DATA_ID:#06x}, as stream/siwnet.dbc gives it)",
    )
    parser.add_argument(
        "--can-tracks-data-id",
        type=_data_id,
        default=DEFAULT_TRACKS_DATA_ID,
        metavar="ID",
        help="E2E data ID of the per-wheel-track --can frames, sent when the model and camera file have "
        f"tracks (default {DEFAULT_TRACKS_DATA_ID:#06x})",
    )
    parser.add_argument(
        "--someip",
        metavar="HOST:PORT",
        help="also publish each record as a SOME/IP notification "
        "from this endpoint, offered with SOME/IP-SD through the host's someipy daemon "
        "(docs/stream.md#someip; needs the [someip] extra)",
    )
    parser.add_argument(
        "--someip-notify",
        metavar="HOST:PORT",
        action="append",
        default=[],
        help="also send each notification to this fixed subscriber, without SD (repeatable)",
    )
    parser.add_argument(
        "--someip-daemon",
        default=DEFAULT_DAEMON_SOCKET,
        metavar="SOCKET",
        help=f"the someipy daemon's socket for --someip (default {DEFAULT_DAEMON_SOCKET})",
    )
    defaults = SomeIpIds()
    for kind in ("service", "instance", "eventgroup", "event"):
        parser.add_argument(
            f"--someip-{kind}",
            type=_someip_id(kind),
            default=getattr(defaults, kind),
            metavar="ID",
            help=f"SOME/IP {kind} ID (default {getattr(defaults, kind):#06x})",
        )
    parser.add_argument(
        "--someip-tracks-service",
        type=_someip_id("tracks_service"),
        default=defaults.tracks_service,
        metavar="ID",
        help="SOME/IP service ID of the friction per wheel track, offered when the model and camera file "
        f"have tracks (default {defaults.tracks_service:#06x})",
    )


def _someip_id(kind: str):
    def parse(text: str) -> int:
        try:
            value = int(text, 0)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a number, e.g. 0x8001") from None
        try:
            return check_id(kind, value)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    return parse


def someip_output(args: argparse.Namespace, tracks: bool = False):
    """The SOME/IP output the options ask for, or None; tracks: the run reports wheel tracks."""
    if not (args.someip or args.someip_notify):
        return None
    ids = SomeIpIds(
        service=args.someip_service,
        instance=args.someip_instance,
        eventgroup=args.someip_eventgroup,
        event=args.someip_event,
        tracks_service=args.someip_tracks_service,
    )
    if tracks and ids.tracks_service == ids.service:
        raise UsageError(f"--someip-service and --someip-tracks-service are both {ids.service:#06x}: give each its own")
    return SomeIpOutput(args.someip, args.someip_notify, ids, args.someip_daemon, tracks)


def _data_id(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number, e.g. 928 or 0x3A0") from None
    try:
        return check_data_id(value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
