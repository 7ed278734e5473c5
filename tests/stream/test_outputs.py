"""Records on the vehicle's networks: CAN frames decoded with the repository's DBC, UDP datagrams."""

import json
import socket

import pytest

from siwnet.regular_files import OutputError
from siwnet.runtime.estimate import Estimate
from siwnet.stream.can_output import DBC_PATH, MESSAGE_ID, CanOutput
from siwnet.stream.can_receiver import E2eReceiver
from siwnet.stream.records import StreamRecord, UdpOutput, parse_host_port
from siwnet.stream.sources import open_source

can = pytest.importorskip("can")
cantools = pytest.importorskip("cantools")
pytest.importorskip("e2e", reason="autosar-e2e (the [can] extra) is not installed")


def ok_record(seq: int = 17) -> StreamRecord:
    return StreamRecord(
        seq=seq,
        status="late",
        frame=40,
        capture_utc="2026-12-16T10:00:00.000000Z",
        capture_mono=5.0,
        time_source="arrival",
        position_s=None,
        estimate=Estimate(0.4567, 0.0812, 0.3301, 0.5912, 0.42),
        age_ms=612.4,
        latency_ms=30.0,
        dropped=300,
    )


def stale_record(seq: int = 18) -> StreamRecord:
    return StreamRecord(
        seq=seq,
        status="stale",
        frame=40,
        capture_utc=None,
        capture_mono=None,
        time_source=None,
        position_s=None,
        age_ms=None,
        error="no frame for 1.0 s",
    )


def test_can_frames_decode_through_the_dbc_to_the_record(tmp_path):
    database = cantools.database.load_file(str(DBC_PATH))
    message = database.get_message_by_frame_id(MESSAGE_ID)
    sender = CanOutput("siwnet-test-dbc", "virtual")
    receiver = can.Bus(channel="siwnet-test-dbc", interface="virtual")
    try:
        sender.send(ok_record())
        sender.send(stale_record())
        frames = [receiver.recv(timeout=2.0) for _ in range(2)]
    finally:
        sender.close()
        receiver.shutdown()
    assert all(f is not None and f.arbitration_id == MESSAGE_ID and not f.is_extended_id and f.dlc == 8 for f in frames)
    late, stale = (message.decode(f.data) for f in frames)
    assert late["FRICTION"] == pytest.approx(0.457, abs=1e-9) and late["SIGMA"] == pytest.approx(0.080, abs=1e-9)
    assert late["LOWER"] == pytest.approx(0.330, abs=1e-9) and late["UPPER"] == pytest.approx(0.591, abs=1e-9)
    assert (late["STATUS"], late["COUNTER"], late["FRAME_AGE"], late["DROPPED"]) == ("LATE", 2, 610, "SATURATED")
    assert stale["STATUS"] == "STALE" and stale["COUNTER"] == 3
    assert all(stale[name] == "NOT_AVAILABLE" for name in ("FRICTION", "LOWER", "UPPER", "SIGMA", "FRAME_AGE"))
    receiver_side = E2eReceiver()
    assert [receiver_side.check(f.data) for f in frames] == ["INITIAL", "OK"]


def test_a_stream_sends_one_can_frame_per_record(mjpeg_server, small_jpegs, small_estimator, stream_run):
    message = cantools.database.load_file(str(DBC_PATH)).get_message_by_frame_id(MESSAGE_ID)
    receiver = can.Bus(channel="siwnet-test-stream", interface="virtual")
    output = CanOutput("siwnet-test-stream", "virtual")
    try:
        with mjpeg_server.MjpegServer(small_jpegs, fps=30) as server:
            run = stream_run(small_estimator, open_source(server.url), outputs=[output], rate_hz=10)
            run.wait_for(lambda records: len(records) >= 4)
            run.stop()
        decoded, statuses, e2e = [], [], E2eReceiver()
        while (frame := receiver.recv(timeout=0.5)) is not None:
            decoded.append(message.decode(frame.data))
            statuses.append(e2e.check(frame.data))
    finally:
        output.close()
        receiver.shutdown()
    assert len(decoded) == len(run.records)
    assert statuses == ["INITIAL"] + ["OK"] * (len(decoded) - 1)
    for record, signals in zip(run.records, decoded):
        assert signals["STATUS"] == record["status"].upper() and signals["COUNTER"] == record["seq"] % 15
        assert signals["FRICTION"] == pytest.approx(record["friction"], abs=0.0005)
        assert signals["UPPER"] == pytest.approx(record["upper"], abs=0.0005)


def test_a_can_channel_that_cannot_open_is_one_line():
    with pytest.raises(OutputError, match="cannot open CAN channel 'nosuchcan0'"):
        CanOutput("nosuchcan0", "socketcan")


def test_udp_datagrams_carry_the_record_as_json():
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(2.0)
    output = UdpOutput(f"127.0.0.1:{receiver.getsockname()[1]}")
    try:
        for record in (ok_record(), stale_record()):
            output.send(record)
        received = [json.loads(receiver.recv(65535)) for _ in range(2)]
    finally:
        output.close()
        receiver.close()
    assert received == [ok_record().as_dict(), stale_record().as_dict()]
    assert received[0]["friction"] == pytest.approx(0.4567) and received[1]["friction"] is None


def test_udp_targets_are_checked():
    assert parse_host_port("[::1]:5005") == ("::1", 5005)
    for bad in ("127.0.0.1", "host:0", ":5005", "host:70000"):
        with pytest.raises(ValueError, match="expected HOST:PORT"):
            parse_host_port(bad)
    with pytest.raises(OutputError, match="cannot resolve"):
        UdpOutput("no-such-host.invalid:5005")
