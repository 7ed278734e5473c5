"""Each record as one SOME/IP notification: offered with SOME/IP-SD through someipy, and to static subscribers.

    siwnet-stream URL --someip 192.168.1.20:30501 [--someip-notify 192.168.1.30:30502]

`--someip HOST:PORT` offers the service (docs/stream.md#someip has the IDs and the payload)
through the host's someipy daemon (`someipyd`, the SOME/IP stack every SOME/IP application
of the host shares, as vsomeip's routing manager is), which sends the SOME/IP-SD offers,
answers subscriptions and sends each notification from HOST:PORT to every subscriber.
`--someip-notify HOST:PORT` sends each notification straight to a fixed endpoint as well,
without SD: the static configuration many ECU networks use. The notification is sent on
the loop's thread without waiting (a thread runs someipy's asyncio loop), so a slow or
absent subscriber never holds the stream. A run that reports wheel tracks also offers a
second service, whose notification carries the record's numbers per wheel track
(stream/someip_tracks.py).
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import math
import socket
import struct
import sys
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone

from siwnet.regular_files import OutputError
from siwnet.stream.records import StreamRecord, parse_host_port
from siwnet.stream.someip_tracks import pack_tracks_payload

DEFAULT_DAEMON_SOCKET = "/tmp/someipyd.sock"  # someipy's own default
PAYLOAD_VERSION = 1
STATUS_CODES = {"ok": 0, "late": 1, "error": 2, "stale": 3}
# seq, status, payload version, dropped, frame, capture UTC (ns), capture mono (s), then seven float32:
# friction, sigma, lower, upper, grip, age_ms, latency_ms. Big-endian, as SOME/IP serialises. 60 bytes.
PAYLOAD = struct.Struct(">IBBHqQd7f")
HEADER = struct.Struct(">HHIHHBBBB")  # service, method (event), length, client, session, versions, type, code
NOTIFICATION = 0x02
PROTOCOL_VERSION = 1
OFFER_TTL_S = 3  # an offer stays valid this long; repeated every second
CYCLIC_OFFER_MS = 1000
EPOCH = datetime(1970, 1, 1, tzinfo=timezone.utc)


@dataclass(frozen=True)
class SomeIpIds:
    service: int = 0x4652
    instance: int = 0x0001
    eventgroup: int = 0x0001
    event: int = 0x8001
    # Friction per wheel track, in a run with tracks: a service of its own (with the instance,
    # event group and event IDs above), so the first service's subscribers get nothing new.
    tracks_service: int = 0x4654
    major_version: int = 1
    minor_version: int = 0


ID_RANGES = {
    "service": (0x0001, 0xFFFE),
    "instance": (0x0001, 0xFFFE),
    "eventgroup": (0x0001, 0xFFFE),
    "event": (0x8000, 0xFFFE),
    "tracks_service": (0x0001, 0xFFFE),
}  # an event ID has the top bit set; 0xFFFF is reserved in each


def check_id(kind: str, value: int) -> int:
    low, high = ID_RANGES[kind]
    if not low <= value <= high:
        raise ValueError(f"{value:#06x}: a SOME/IP {kind.replace('_', ' ')} ID is {low:#06x} to {high:#06x}")
    return value


def check_tracks_ids(ids: SomeIpIds) -> None:
    """OutputError unless the tracks service differs from the first: a subscriber of the first must get
    only the notifications it got before."""
    if ids.tracks_service == ids.service:
        raise OutputError(
            f"SOME/IP: the service ID {ids.service:#06x} is given to both the friction and the wheel track "
            "service; each needs its own"
        )


def pack_payload(record: StreamRecord) -> bytes:
    """The notification's payload (docs/stream.md#someip): NaN where a number is not available."""
    estimate = record.estimate

    def number(value: float | None) -> float:
        return math.nan if value is None else float(value)

    numbers = [number(getattr(estimate, name, None)) for name in ("friction", "sigma", "lower", "upper", "grip")]
    return PAYLOAD.pack(
        record.seq % (1 << 32),
        STATUS_CODES[record.status],
        PAYLOAD_VERSION,
        min(record.dropped, 0xFFFF),
        -1 if record.frame is None else record.frame,
        _utc_ns(record.capture_utc),
        number(record.capture_mono),
        *numbers,
        number(record.age_ms),
        number(record.latency_ms),
    )


def unpack_payload(payload: bytes) -> dict[str, int | float]:
    """The payload's fields by name (the receiving side; the tests decode with it)."""
    names = (
        "seq",
        "status",
        "version",
        "dropped",
        "frame",
        "capture_utc_ns",
        "capture_mono",
        "friction",
        "sigma",
        "lower",
        "upper",
        "grip",
        "age_ms",
        "latency_ms",
    )
    return dict(zip(names, PAYLOAD.unpack(payload), strict=True))


def _utc_ns(text: str | None) -> int:
    if not text:
        return 0
    moment = datetime.fromisoformat(text.replace("Z", "+00:00"))
    ns = (moment - EPOCH) // timedelta(microseconds=1) * 1000
    return ns if 0 < ns < 1 << 64 else 0  # a file's mtime before 1970 or past 2554: sent as none


def _endpoint(what: str, text: str) -> tuple[str, int]:
    try:
        host, port = parse_host_port(text)
        ipaddress.ip_address(host)
    except ValueError as error:
        raise OutputError(
            f"{what} {text!r}: expected an IP address and port, e.g. 192.168.1.20:30501 ({error})"
        ) from None
    return host, port


def _quiet_someipy() -> None:
    """someipy logs to stdout, where the records may go: its warnings and errors go to stderr instead."""
    from someipy.someipy_logging import set_someipy_log_level

    set_someipy_log_level(logging.WARNING)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("siwnet-stream: someipy %(name)s: %(message)s"))
    for name in ("someipyd_client", "server_service_instance", "client_service_instance", "tcp_connection"):
        logger = logging.getLogger(f"someipy.{name}")
        if not logger.handlers:
            logger.addHandler(handler)


class OfferedService:
    """The service offered through the someipy daemon, on an asyncio loop of its own thread."""

    def __init__(self, endpoint: tuple[str, int], ids: SomeIpIds, daemon_socket: str, tracks: bool = False):
        try:
            import someipy
        except ImportError:
            raise OutputError(
                "SOME/IP output needs someipy, which is not installed: pip install 'siwnet[someip]'"
            ) from None
        _check_daemon(daemon_socket, endpoint[0])
        _quiet_someipy()
        self._someipy = someipy
        self.ids = ids
        self.tracks = tracks
        self.failures = 0
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="siwnet-someip", daemon=True)
        self._thread.start()
        try:
            asyncio.run_coroutine_threadsafe(self._start(endpoint, daemon_socket), self._loop).result(timeout=10)
        except Exception as error:
            self._stop_loop()
            raise OutputError(
                f"SOME/IP: the someipy daemon at {daemon_socket} did not take the offer: "
                f"{error or type(error).__name__}"
            ) from None

    async def _start(self, endpoint: tuple[str, int], daemon_socket: str) -> None:
        someipy, ids = self._someipy, self.ids
        self._daemon = await someipy.connect_to_someipy_daemon({"socket_path": daemon_socket})
        self._instances = {}
        for service_id in (ids.service, ids.tracks_service) if self.tracks else (ids.service,):
            event = someipy.Event(id=ids.event, protocol=someipy.TransportLayerProtocol.UDP)
            service = (
                someipy.ServiceBuilder()
                .with_service_id(service_id)
                .with_major_version(ids.major_version)
                .with_minor_version(ids.minor_version)
                .with_eventgroup(someipy.EventGroup(id=ids.eventgroup, events=[event]))
                .build()
            )
            instance = someipy.ServerServiceInstance(
                self._daemon,
                service,
                instance_id=ids.instance,
                endpoint_ip=endpoint[0],
                endpoint_port=endpoint[1],
                ttl=OFFER_TTL_S,
                cyclic_offer_delay_ms=CYCLIC_OFFER_MS,
            )
            await instance.start_offer()
            self._instances[service_id] = instance

    def notify(self, payload: bytes, service_id: int) -> None:
        self._loop.call_soon_threadsafe(self._send, payload, service_id)

    def _send(self, payload: bytes, service_id: int) -> None:
        try:
            self._instances[service_id].send_event(self.ids.eventgroup, self.ids.event, payload)
        except Exception:  # the daemon connection is gone: counted, the stream goes on
            self.failures += 1

    async def _stop(self) -> None:
        for instance in self._instances.values():
            await instance.stop_offer()
        await self._daemon.disconnect_from_daemon()

    def close(self) -> None:
        """Stop offering (a StopOffer to the network) and leave the daemon."""
        from someipy.someipy_logging import set_someipy_log_level

        set_someipy_log_level(logging.CRITICAL)  # someipy logs its own orderly disconnect as errors
        try:
            asyncio.run_coroutine_threadsafe(self._stop(), self._loop).result(timeout=5)
        except Exception:
            pass  # the daemon went away first: nothing left to stop
        self._stop_loop()

    def _stop_loop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=5)
        if not self._thread.is_alive():
            self._loop.close()


def _check_daemon(path: str, host: str) -> None:
    """A one-line error at once when no daemon listens (someipy itself retries for 3 s, logging each try)."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(1.0)
    try:
        probe.connect(path)
    except OSError as error:
        raise OutputError(
            f"SOME/IP: no someipy daemon at {path} ({error.strerror or error}): start the someipyd "
            f'daemon with a configuration whose "interface" is "{host}" and "socket_path" is "{path}", '
            "or give the stream its socket (docs/stream.md#someip)"
        ) from None
    finally:
        probe.close()


class SomeIpOutput:
    """An output of the stream loop: one SOME/IP notification per record, offered and/or sent to fixed endpoints.

    tracks: the run reports wheel tracks, so each record also goes as the tracks service's notification.
    """

    def __init__(
        self,
        endpoint: str | None,
        notify: Sequence[str] = (),
        ids: SomeIpIds = SomeIpIds(),
        daemon_socket: str = DEFAULT_DAEMON_SOCKET,
        tracks: bool = False,
    ):
        if tracks:
            check_tracks_ids(ids)
        self.ids = ids
        self.tracks = tracks
        self.failures = 0
        self._static = [_endpoint("SOME/IP notify address", target) for target in notify]
        offered = _endpoint("SOME/IP offer address", endpoint) if endpoint else None
        self._socket = None
        if self._static:
            family = socket.AF_INET6 if ":" in self._static[0][0] else socket.AF_INET
            self._socket = socket.socket(family, socket.SOCK_DGRAM)
        self._sessions = {ids.service: 0, ids.tracks_service: 0}  # each service counts its own
        try:
            self._offered = OfferedService(offered, ids, daemon_socket, tracks) if offered else None
        except BaseException:
            if self._socket is not None:
                self._socket.close()
            raise

    def send(self, record: StreamRecord) -> None:
        self._notify(pack_payload(record), self.ids.service)
        if self.tracks:
            self._notify(pack_tracks_payload(record, _utc_ns(record.capture_utc)), self.ids.tracks_service)

    def _notify(self, payload: bytes, service_id: int) -> None:
        if self._offered is not None:
            self._offered.notify(payload, service_id)
        if self._socket is None:
            return
        session = self._sessions[service_id] = self._sessions[service_id] % 0xFFFF + 1  # 1 to 0xFFFF: 0 is none
        header = HEADER.pack(
            service_id,
            self.ids.event,
            8 + len(payload),
            0,
            session,
            PROTOCOL_VERSION,
            self.ids.major_version,
            NOTIFICATION,
            0,
        )
        for address in self._static:
            try:
                self._socket.sendto(header + payload, address)
            except OSError:
                self.failures += 1  # no route, no listener: the vehicle network's problem, not a reason to stop

    def close(self) -> None:
        if self._offered is not None:
            self.failures += self._offered.failures
            self._offered.close()
        if self._socket is not None:
            self._socket.close()
