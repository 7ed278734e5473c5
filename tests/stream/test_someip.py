"""siwnet-stream --someip: SOME/IP notifications to a subscriber in another process (through SOME/IP-SD, two
someipy daemons on two loopback addresses, as two ECUs), to a static subscriber, decoded by tshark's dissector."""

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from siwnet.models import DEFAULT_INT8_MODEL
from siwnet.regular_files import OutputError
from siwnet.runtime.estimate import Estimate
from siwnet.stream.records import StreamRecord
from siwnet.stream.someip_output import HEADER, PAYLOAD, SomeIpIds, SomeIpOutput, pack_payload, unpack_payload
from siwnet.stream.someip_tracks import TRACKS_PAYLOAD, pack_tracks_payload, unpack_tracks_payload

pytest.importorskip("someipy")
COMMAND = [sys.executable, "-m", "siwnet.commands.stream"]
SUBSCRIBER = Path(__file__).with_name("someip_subscriber.py")
SERVICE_PORT, SUBSCRIBER_PORT = 30501, 30502


def start_daemon(folder: Path, name: str, interface: str) -> tuple[subprocess.Popen, Path]:
    socket_path = folder / f"{name}.sock"
    config = folder / f"{name}.json"
    config.write_text(json.dumps({"socket_path": str(socket_path), "interface": interface, "log_level": "ERROR"}))
    daemon = subprocess.Popen(
        [sys.executable, "-m", "someipy.someipyd", "--config", str(config)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 20
    while not socket_path.exists():
        assert daemon.poll() is None and time.monotonic() < deadline, "the someipy daemon did not start"
        time.sleep(0.05)
    return daemon, socket_path


@pytest.fixture
def two_ecus(tmp_path):
    """someipy daemons on 127.0.0.1 (siwnet's) and 127.0.0.2 (the subscriber's): SD between them over loopback."""
    short = Path(os.environ.get("TMPDIR", "/tmp")) / f"siwnet-someip-{os.getpid()}"  # a socket path is <= 107 bytes
    short.mkdir(exist_ok=True)
    daemons = [start_daemon(short, "vehicle", "127.0.0.1"), start_daemon(short, "consumer", "127.0.0.2")]
    yield daemons[0][1], daemons[1][1]
    for daemon, _ in daemons:
        daemon.send_signal(signal.SIGINT)
    for daemon, path in daemons:
        try:
            daemon.wait(timeout=10)
        except subprocess.TimeoutExpired:
            daemon.kill()
            daemon.wait()
        path.unlink(missing_ok=True)
    shutil.rmtree(short, ignore_errors=True)


def record(seq: int, status: str = "ok") -> StreamRecord:
    estimate = Estimate(0.4567, 0.0812, 0.3301, 0.5912, 0.42) if status == "ok" else None
    return StreamRecord(
        seq=seq,
        status=status,
        frame=40 + seq,
        capture_utc="2026-12-16T10:00:00.250000Z",
        capture_mono=5.0,
        time_source="arrival",
        position_s=None,
        estimate=estimate,
        age_ms=61.5 if estimate else None,
        latency_ms=30.0 if estimate else None,
        dropped=2,
    )


def test_the_payload_is_the_documented_layout():
    fields = unpack_payload(pack_payload(record(7)))
    assert PAYLOAD.size == 60
    assert (fields["seq"], fields["status"], fields["version"], fields["dropped"], fields["frame"]) == (7, 0, 1, 2, 47)
    assert fields["capture_utc_ns"] == 1797415200_250000000 and fields["capture_mono"] == 5.0
    assert fields["friction"] == pytest.approx(0.4567, abs=1e-6) and fields["upper"] == pytest.approx(0.5912, abs=1e-6)
    for odd in ("1960-01-01T00:00:00.000000Z", "9999-12-31T23:59:59.999999Z"):  # a watch folder file's mtime
        assert unpack_payload(pack_payload(replace(record(9), capture_utc=odd)))["capture_utc_ns"] == 0
    stale = unpack_payload(pack_payload(record(8, "stale")))
    assert stale["status"] == 3 and all(math.isnan(stale[name]) for name in ("friction", "sigma", "age_ms"))


def test_static_notifications_have_the_someip_header():
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(2.0)
    output = SomeIpOutput(None, [f"127.0.0.1:{receiver.getsockname()[1]}"])
    try:
        for seq in range(3):
            output.send(record(seq))
        datagrams = [receiver.recv(2048) for _ in range(3)]
    finally:
        output.close()
        receiver.close()
    for session, datagram in enumerate(datagrams, start=1):
        service, event, length, client, got_session, protocol, interface, kind, code = HEADER.unpack(datagram[:16])
        assert (service, event, length, client, got_session) == (0x4652, 0x8001, 8 + PAYLOAD.size, 0, session)
        assert (protocol, interface, kind, code) == (1, 1, 0x02, 0)
        assert unpack_payload(datagram[16:])["seq"] == session - 1


def run_stream_with_subscriber(
    mjpeg_server, small_jpegs, small_camera_path, tmp_path, daemons, seconds: float, extra=(), capture=None
):
    vehicle_socket, consumer_socket = daemons
    static = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    static.bind(("127.0.0.1", 0))
    static.settimeout(0.5)
    static_port = static.getsockname()[1]
    if capture is not None:
        capture(static_port)
    heard = tmp_path / "subscriber.jsonl"  # a file, not a pipe: a full pipe would stall the subscriber
    with open(heard, "w") as lines:
        subscriber = subprocess.Popen(
            [
                sys.executable,
                str(SUBSCRIBER),
                str(consumer_socket),
                "127.0.0.2",
                str(SUBSCRIBER_PORT),
                str(seconds + 8),
            ],
            stdout=lines,
        )
    out = tmp_path / "records.jsonl"
    try:
        with mjpeg_server.MjpegServer(small_jpegs, fps=10) as server:
            done = subprocess.run(
                [
                    *COMMAND,
                    server.url,
                    "--model",
                    str(DEFAULT_INT8_MODEL),
                    "--calib",
                    str(small_camera_path),
                    "--threads",
                    "1",
                    "-o",
                    str(out),
                    "--duration",
                    str(seconds),
                    "--someip",
                    f"127.0.0.1:{SERVICE_PORT}",
                    "--someip-daemon",
                    str(vehicle_socket),
                    "--someip-notify",
                    f"127.0.0.1:{static_port}",
                    *extra,
                ],
                capture_output=True,
                text=True,
                timeout=seconds + 60,
            )
        assert done.returncode == 0, done.stderr
        statics = []
        try:
            while True:
                statics.append(static.recv(2048))
        except TimeoutError:
            pass
    finally:
        static.close()
        subscriber.send_signal(signal.SIGTERM)
        subscriber.wait(timeout=30)
    records = [json.loads(line) for line in out.read_text().splitlines()]
    notifications = [json.loads(line) for line in heard.read_text().splitlines() if '"fields"' in line]
    return records, notifications, statics, done.stderr, static_port


@pytest.mark.slow
def test_a_subscriber_in_another_process_gets_one_notification_per_record(
    mjpeg_server, small_jpegs, small_camera_path, tmp_path, two_ecus
):
    records, notifications, statics, stderr, _ = run_stream_with_subscriber(
        mjpeg_server, small_jpegs, small_camera_path, tmp_path, two_ecus, seconds=6
    )
    assert "someipy" not in stderr  # nothing went wrong in the SOME/IP stack
    by_seq = {r["seq"]: r for r in records}
    seqs = [n["fields"]["seq"] for n in notifications]
    assert len(records) >= 40 and len(seqs) >= 20, (len(records), len(seqs))
    # from its subscription on, the subscriber has every record once, in order
    assert seqs == list(range(seqs[0], records[-1]["seq"] + 1))
    for notification in notifications:
        fields, expected = notification["fields"], by_seq[notification["fields"]["seq"]]
        assert notification["event"] == 0x8001 and fields["frame"] == expected["frame"]
        assert fields["status"] == {"ok": 0, "late": 1, "error": 2, "stale": 3}[expected["status"]]
        assert fields["friction"] == pytest.approx(expected["friction"], abs=1e-6)
    # the static subscriber has every record, without SD
    assert [unpack_payload(d[16:])["seq"] for d in statics] == [r["seq"] for r in records]
    latencies = sorted(
        (n["t"] - (by_seq[n["fields"]["seq"]]["capture_mono"] + by_seq[n["fields"]["seq"]]["age_ms"] / 1000)) * 1000
        for n in notifications
    )
    p99 = latencies[min(len(latencies) - 1, math.ceil(0.99 * len(latencies)) - 1)]
    print(
        f"record to subscriber: p50 {latencies[len(latencies) // 2]:.2f} ms, p99 {p99:.2f} ms, "
        f"n={len(latencies)}, load {os.getloadavg()[0]:.1f}"
    )
    # The goal (p99 <= 5 ms) is measured by benchmarks/someip_cost.py; on a shared CI machine this bound
    # only catches a path that waits (a poll, a timer) instead of sending at once.
    assert latencies[0] > 0 and latencies[len(latencies) // 2] <= 50.0


def tshark_or_skip() -> str:
    tshark = shutil.which("tshark")
    if tshark is None:
        pytest.skip("tshark is not installed (apt-get install tshark)")
    if os.geteuid() != 0:
        pytest.skip("capturing on lo needs root")
    return tshark


@pytest.mark.slow
def test_tshark_decodes_the_offers_subscriptions_and_notifications(
    mjpeg_server, small_jpegs, small_camera_path, tmp_path, two_ecus
):
    tshark = tshark_or_skip()
    pcap = tmp_path / "someip.pcapng"
    started = {}

    def capture(static_port: int) -> None:
        ports = (30490, SERVICE_PORT, SUBSCRIBER_PORT, static_port)
        started["process"] = process = subprocess.Popen(
            [tshark, "-i", "lo", "-f", " or ".join(f"udp port {port}" for port in ports), "-w", str(pcap)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 30
        line = ""
        while "Capturing on" not in line:
            assert process.poll() is None and time.monotonic() < deadline, process.stderr.read()
            line = process.stderr.readline()
        started["port"] = static_port

    try:
        records, notifications, statics, _, static_port = run_stream_with_subscriber(
            mjpeg_server, small_jpegs, small_camera_path, tmp_path, two_ecus, seconds=4, capture=capture
        )
        time.sleep(0.5)
    finally:
        started["process"].send_signal(signal.SIGINT)
        started["process"].wait(timeout=30)
        started["process"].stderr.close()
    fields = [
        "udp.srcport",
        "udp.dstport",
        "someip.serviceid",
        "someip.methodid",
        "someip.messagetype",
        "someip.length",
        "someipsd.entry.type",
        "someipsd.entry.serviceid",
        "someipsd.entry.instanceid",
    ]
    decode = [arg for port in (30490, SERVICE_PORT, static_port) for arg in ("-d", f"udp.port=={port},someip")]
    done = subprocess.run(
        [
            tshark,
            "-r",
            str(pcap),
            *decode,
            "-T",
            "fields",
            "-E",
            "separator=|",
            *[arg for field in fields for arg in ("-e", field)],
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    rows = [dict(zip(fields, line.split("|"), strict=True)) for line in done.stdout.splitlines()]
    events = [r for r in rows if r["someip.messagetype"] == "0x02" and r["someip.methodid"] == "0x8001"]
    to_subscriber = [
        r for r in events if (r["udp.srcport"], r["udp.dstport"]) == (str(SERVICE_PORT), str(SUBSCRIBER_PORT))
    ]
    to_static = [r for r in events if r["udp.dstport"] == str(static_port)]
    assert all(r["someip.serviceid"] == "0x4652" and r["someip.length"] == str(8 + PAYLOAD.size) for r in events)
    assert len(to_subscriber) == len(notifications) and len(to_static) == len(statics) == len(records)
    sd = [r for r in rows if r["someipsd.entry.type"]]
    offers = [
        r for r in sd if "0x01" in r["someipsd.entry.type"].split(",") and "0x4652" in r["someipsd.entry.serviceid"]
    ]
    subscribes = [r for r in sd if "0x06" in r["someipsd.entry.type"].split(",")]
    acks = [r for r in sd if "0x07" in r["someipsd.entry.type"].split(",")]
    assert len(offers) >= 3 and subscribes and acks, sd[:5]  # cyclic offers once a second over 4 s


# Friction per wheel track: the tracks event in an event group of its own -----------------------------


def tracks_record(seq: int, status: str = "ok", tracks: bool = True) -> StreamRecord:
    base = record(seq, status)
    if base.estimate is None or not tracks:
        return base
    per_track = {"left": Estimate(0.21, 0.05, 0.13, 0.3, 0.24), "right": Estimate(0.74, 0.04, 0.66, 0.81, 0.63)}
    return replace(base, estimate=replace(base.estimate, tracks=per_track))


def test_the_tracks_payload_is_the_documented_layout():
    fields = unpack_tracks_payload(pack_tracks_payload(tracks_record(7), 1797415200_250000000))
    assert TRACKS_PAYLOAD.size == 56
    assert (fields["seq"], fields["status"], fields["version"], fields["tracks"], fields["frame"]) == (7, 0, 1, 2, 47)
    assert fields["capture_utc_ns"] == 1797415200_250000000
    assert fields["friction_left"] == pytest.approx(0.21, abs=1e-6) and fields["upper_right"] == pytest.approx(0.81)
    stale = unpack_tracks_payload(pack_tracks_payload(tracks_record(8, "stale"), 0))
    assert stale["status"] == 3 and all(math.isnan(stale[f"friction_{side}"]) for side in ("left", "right"))
    # a result with numbers but none per track (a fused one) is an error here, never the whole ROI's numbers
    fused = unpack_tracks_payload(pack_tracks_payload(tracks_record(9, tracks=False), 0))
    assert fused["status"] == 2 and math.isnan(fused["lower_left"]) and math.isnan(fused["upper_right"])


def static_datagrams(tracks: bool, records: list[StreamRecord]) -> list[bytes]:
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(1.0)
    output = SomeIpOutput(None, [f"127.0.0.1:{receiver.getsockname()[1]}"], tracks=tracks)
    datagrams = []
    try:
        for one in records:
            output.send(one)
        while True:
            datagrams.append(receiver.recv(2048))
    except TimeoutError:
        pass
    finally:
        output.close()
        receiver.close()
    return datagrams


def test_static_notifications_carry_the_tracks_event_only_in_a_run_with_tracks():
    records = [tracks_record(0), tracks_record(1, "error"), tracks_record(2)]
    without = static_datagrams(False, records)
    # a run without tracks: the notifications it sent before, byte for byte, and nothing else
    assert [HEADER.unpack(d[:16])[1] for d in without] == [0x8001] * 3
    assert [d[16:] for d in without] == [pack_payload(r) for r in records]
    with_tracks = static_datagrams(True, records)
    assert [HEADER.unpack(d[:16])[:2] for d in with_tracks] == [(0x4652, 0x8001), (0x4654, 0x8001)] * 3
    assert with_tracks[0::2] == without  # the first service's notifications unchanged, sessions included
    for session, datagram in enumerate(with_tracks[1::2], start=1):
        service, event, length, _, got_session, *_ = HEADER.unpack(datagram[:16])
        assert (service, event, length, got_session) == (0x4654, 0x8001, 8 + TRACKS_PAYLOAD.size, session)
    decoded = [unpack_tracks_payload(d[16:]) for d in with_tracks[1::2]]
    assert [(d["seq"], d["status"]) for d in decoded] == [(0, 0), (1, 2), (2, 0)]
    assert decoded[2]["friction_right"] == pytest.approx(0.74) and math.isnan(decoded[1]["friction_left"])


def test_a_tracks_service_equal_to_the_first_is_refused():
    with pytest.raises(OutputError, match="each needs its own"):
        SomeIpOutput(None, ["127.0.0.1:30599"], SomeIpIds(tracks_service=0x4652), tracks=True)
    SomeIpOutput(None, ["127.0.0.1:30599"], SomeIpIds(tracks_service=0x4652)).close()  # no tracks: not used


@pytest.mark.slow
def test_subscribers_of_the_tracks_service_get_the_tracks_and_others_what_they_got_before(
    mjpeg_server, tmp_path, two_ecus
):
    from siwnet.cameras import DEFAULT_CAMERA
    from siwnet.models import TRACKS_MODEL
    from siwnet.runtime.estimator import FrictionEstimator
    from siwnet.stream.captured_frame import CapturedFrame
    from siwnet.stream.loop import estimate_frame

    vehicle_socket, consumer_socket = two_ecus
    # the subscriber of the first service only on a third ECU: a daemon hands a notification to every client
    # of the service on its host, so two subscribers on one daemon would each get the other's too
    third, third_socket = start_daemon(Path(str(consumer_socket)).parent, "older", "127.0.0.3")
    frames = sorted((Path(__file__).parents[2] / "examples" / "frames").glob("*.jpg"))[:4]
    seconds = 6
    heard = {name: tmp_path / f"{name}.jsonl" for name in ("tracks", "plain")}
    subscribers = []
    for (name, path), daemon, host in zip(heard.items(), (consumer_socket, third_socket), ("127.0.0.2", "127.0.0.3")):
        with open(path, "w") as lines:
            extra = ["tracks"] if name == "tracks" else []
            subscribers.append(
                subprocess.Popen(
                    [sys.executable, str(SUBSCRIBER), str(daemon), host, str(SUBSCRIBER_PORT), str(seconds + 8)]
                    + extra,
                    stdout=lines,
                )
            )
    out = tmp_path / "records.jsonl"
    try:
        with mjpeg_server.MjpegServer([path.read_bytes() for path in frames], fps=10) as server:
            done = subprocess.run(
                [
                    *COMMAND,
                    server.url,
                    "--model",
                    str(TRACKS_MODEL),
                    "--calib",
                    str(DEFAULT_CAMERA),
                    "--threads",
                    "1",
                    "--rate",
                    "5",
                    "-o",
                    str(out),
                    "--duration",
                    str(seconds),
                    "--someip",
                    f"127.0.0.1:{SERVICE_PORT}",
                    "--someip-daemon",
                    str(vehicle_socket),
                ],
                capture_output=True,
                text=True,
                timeout=seconds + 60,
            )
        assert done.returncode == 0, done.stderr
    finally:
        for subscriber in subscribers:
            subscriber.send_signal(signal.SIGTERM)
            subscriber.wait(timeout=30)
        third.send_signal(signal.SIGINT)
        try:
            third.wait(timeout=10)
        except subprocess.TimeoutExpired:
            third.kill()
            third.wait()
    assert "someipy" not in done.stderr
    records = {r["seq"]: r for r in (json.loads(line) for line in out.read_text().splitlines())}
    got = {
        name: [json.loads(line) for line in path.read_text().splitlines() if '"fields"' in line]
        for name, path in heard.items()
    }
    # the subscriber of the first service only: its notifications, once per record, as before
    plain = [n["fields"]["seq"] for n in got["plain"]]
    assert {n["service"] for n in got["plain"]} == {"friction"} and len(plain) >= 10
    assert plain == list(range(plain[0], max(records) + 1))
    whole = {n["fields"]["seq"]: n["fields"] for n in got["tracks"] if n["service"] == "friction"}
    tracks = {n["fields"]["seq"]: n["fields"] for n in got["tracks"] if n["service"] == "tracks"}
    assert len(got["tracks"]) == len(whole) + len(tracks)  # each notification once
    assert sorted(tracks) == list(range(min(tracks), max(records) + 1))  # from its subscription on, in order
    # each service is found by its own offer (once a second): the second subscription may start later
    assert len(tracks) >= 10 and set(tracks) <= set(whole)
    # each record's track numbers: those of the frame its whole-ROI friction says it was
    estimator = FrictionEstimator(TRACKS_MODEL, DEFAULT_CAMERA)
    expected = [estimate_frame(estimator, CapturedFrame(data=path.read_bytes())) for path in frames]
    checked = 0
    for seq, fields in tracks.items():
        assert fields["frame"] == records[seq]["frame"] and fields["tracks"] == 2
        assert fields["status"] == {"ok": 0, "late": 1, "error": 2, "stale": 3}[records[seq]["status"]]
        if fields["status"] not in (0, 1):
            continue
        (frame,) = [e for e in expected if abs(e.friction - records[seq]["friction"]) < 1e-5]
        for side in ("left", "right"):
            for field in ("friction", "sigma", "lower", "upper"):
                assert fields[f"{field}_{side}"] == pytest.approx(getattr(frame.tracks[side], field), abs=1e-5)
        checked += 1
    assert checked >= 8
