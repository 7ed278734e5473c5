"""SIWNET_FRICTION_TRACKS: the per-wheel-track CAN frame beside SIWNET_FRICTION, held to autosar-e2e's
check and to cantools reading stream/siwnet.dbc; a run without tracks sends what it sent before."""

import json
from pathlib import Path

import pytest

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import TRACKS_MODEL
from siwnet.regular_files import OutputError
from siwnet.runtime.estimate import Estimate
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.session import SessionSettings
from siwnet.stream.can_output import (
    DBC_PATH,
    DEFAULT_DATA_ID,
    DEFAULT_TRACKS_DATA_ID,
    MESSAGE_ID,
    TRACKS_MESSAGE_ID,
    CanOutput,
    protected_frame,
)
from siwnet.stream.can_receiver import E2eReceiver, decode
from siwnet.stream.records import StreamRecord
from siwnet.stream.sources import open_source

can = pytest.importorskip("can")
cantools = pytest.importorskip("cantools")
e2e_p01 = pytest.importorskip("e2e.p01", reason="autosar-e2e (the [can] extra) is not installed")

REPO = Path(__file__).resolve().parents[2]
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))
# SIWNET_FRICTION of these records as the code before the tracks frame packed them (layout 2).
RECORDS_BEFORE = (
    (0, "ok", Estimate(0.512, 0.06, 0.401, 0.633, 0.46), "4300004696e70303"),
    (17, "late", Estimate(0.1, 0.3, 0.0, 0.7, 0.16), "cf126400c0eb1283"),
    (3, "error", None, "9b23ffffffff3fc3"),
    (29, "stale", None, "313effffffffffff"),
)


def passes(data: bytes, data_id: int) -> bool:
    return e2e_p01.e2e_p01_check(bytearray(data), data_id, data_id_mode=e2e_p01.E2E_P01_DATAID_BOTH)


def record(seq: int, status: str, estimate: Estimate | None) -> StreamRecord:
    return StreamRecord(
        seq=seq,
        status=status,
        frame=seq,
        capture_utc=None,
        capture_mono=None,
        time_source=None,
        position_s=None,
        estimate=estimate,
        age_ms=None if status == "stale" else 123.0,
        dropped=seq % 5,
    )


def with_tracks(friction: float, left: tuple, right: tuple) -> Estimate:
    tracks = {name: Estimate(*numbers, 0.0) for name, numbers in (("left", left), ("right", right))}
    return Estimate(friction, 0.05, friction - 0.1, friction + 0.1, 0.4, tracks)


def received(bus) -> list:
    frames = []
    while (frame := bus.recv(timeout=0.5)) is not None:
        frames.append(frame)
    return frames


class KeptRecords:
    """An output that keeps the records themselves (their track numbers included)."""

    def __init__(self):
        self.records: list[StreamRecord] = []

    def send(self, record: StreamRecord) -> None:
        self.records.append(record)

    def close(self) -> None:
        pass


@pytest.fixture(scope="module")
def tracks_estimator():
    """The bundled per-track model with the bundled camera (whose file has the model's tracks)."""
    return FrictionEstimator(TRACKS_MODEL, DEFAULT_CAMERA, settings=SessionSettings(intra_op_threads=1))


def test_a_run_without_tracks_sends_exactly_the_frames_it_sent_before():
    sender = CanOutput("siwnet-tracks-none", "virtual")
    receiver = can.Bus(channel="siwnet-tracks-none", interface="virtual")
    try:
        for seq, status, estimate, _ in RECORDS_BEFORE:
            # the track numbers an estimate may carry change nothing in a run without tracks
            if estimate is not None:
                estimate = Estimate(
                    estimate.friction,
                    estimate.sigma,
                    estimate.lower,
                    estimate.upper,
                    estimate.grip,
                    {"left": estimate, "right": estimate},
                )
            sender.send(record(seq, status, estimate))
        frames = received(receiver)
    finally:
        sender.close()
        receiver.shutdown()
    assert [(frame.arbitration_id, bytes(frame.data).hex()) for frame in frames] == [
        (MESSAGE_ID, before) for *_, before in RECORDS_BEFORE
    ]


def test_the_tracks_frame_packs_each_track_and_widens_its_interval_to_the_grid():
    estimate = with_tracks(0.5, (0.2, 0.05, 0.2, 0.2001), (0.9, 0.05, 0.8039, 1.0))
    frame = protected_frame(record(7, "ok", estimate), DEFAULT_TRACKS_DATA_ID, tracks=True)
    assert passes(frame, DEFAULT_TRACKS_DATA_ID) and not passes(frame, DEFAULT_DATA_ID)
    signals = decode(TRACKS_MESSAGE_ID, frame)
    assert signals == {
        "counter": 7,
        "status": "ok",
        "friction_left": 0.2,
        "lower_left": 0.2,  # 0.2 is a step: not a step lower
        "upper_left": 0.204,  # 0.2001 rounded up
        "friction_right": 0.9,
        "lower_right": 0.8,  # 0.8039 rounded down
        "upper_right": 1.0,
    }
    message = cantools.database.load_file(str(DBC_PATH)).get_message_by_frame_id(TRACKS_MESSAGE_ID)
    by_dbc = message.decode(frame, decode_choices=False)
    assert {name.lower(): value for name, value in by_dbc.items() if name != "CRC"} == pytest.approx(
        {**signals, "status": 0}
    )


@pytest.mark.parametrize(
    "status, estimate, code",
    [
        ("error", None, 2),
        ("stale", None, 3),
        # a result with numbers but none per track (a fused one) is never sent as track numbers
        ("ok", Estimate(0.5, 0.05, 0.4, 0.6, 0.4), 2),
    ],
)
def test_a_record_without_track_numbers_says_so(status, estimate, code):
    frame = protected_frame(record(20, status, estimate), DEFAULT_TRACKS_DATA_ID, tracks=True)
    assert passes(frame, DEFAULT_TRACKS_DATA_ID)
    assert frame[1] == (code << 4 | 20 % 15) and frame[2:] == b"\xff" * 6
    numbers = decode(TRACKS_MESSAGE_ID, frame)
    assert all(
        numbers[f"{name}_{side}"] is None for name in ("friction", "lower", "upper") for side in ("left", "right")
    )


def test_the_dbc_describes_the_tracks_message_with_a_data_id_of_its_own():
    database = cantools.database.load_file(str(DBC_PATH))
    message = database.get_message_by_frame_id(TRACKS_MESSAGE_ID)
    assert message.name == "SIWNET_FRICTION_TRACKS" and message.length == 8
    attributes = {name: attribute.value for name, attribute in message.dbc.attributes.items()}
    assert attributes == {
        "E2E_Profile": "AUTOSAR E2E Profile 1",
        "E2E_DataID": DEFAULT_TRACKS_DATA_ID,
        "LayoutVersion": 1,
    }
    assert DEFAULT_TRACKS_DATA_ID != DEFAULT_DATA_ID
    layout = {signal.name: (signal.start, signal.length, signal.scale) for signal in message.signals}
    assert layout == {
        "CRC": (0, 8, 1),
        "COUNTER": (8, 4, 1),
        "STATUS": (12, 4, 1),
        "FRICTION_LEFT": (16, 8, 0.004),
        "LOWER_LEFT": (24, 8, 0.004),
        "UPPER_LEFT": (32, 8, 0.004),
        "FRICTION_RIGHT": (40, 8, 0.004),
        "LOWER_RIGHT": (48, 8, 0.004),
        "UPPER_RIGHT": (56, 8, 0.004),
    }


def test_one_data_id_for_both_messages_is_refused():
    with pytest.raises(OutputError, match="each message needs a data ID of its own"):
        CanOutput("siwnet-tracks-same-id", "virtual", 0x123, tracks=True, tracks_data_id=0x123)


def test_a_stream_with_tracks_sends_both_frames_for_every_record(mjpeg_server, tracks_estimator, stream_run):
    channel = "siwnet-tracks-stream"
    receiver = can.Bus(channel=channel, interface="virtual")
    kept = KeptRecords()
    output = CanOutput(channel, "virtual", tracks=True)
    try:
        with mjpeg_server.MjpegServer([path.read_bytes() for path in FRAMES], fps=10) as server:
            run = stream_run(tracks_estimator, open_source(server.url), outputs=[kept, output], rate_hz=5)
            run.wait_for(lambda records: len(records) >= 4)
            run.stop()
        frames = received(receiver)
    finally:
        output.close()
        receiver.shutdown()
    records = kept.records
    assert len(frames) == 2 * len(records) and output.failures == 0
    assert [frame.arbitration_id for frame in frames] == [MESSAGE_ID, TRACKS_MESSAGE_ID] * len(records)
    whole, tracks = E2eReceiver(), E2eReceiver(DEFAULT_TRACKS_DATA_ID)
    assert [whole.check(bytes(frame.data)) for frame in frames[0::2]] == ["INITIAL"] + ["OK"] * (len(records) - 1)
    assert [tracks.check(bytes(frame.data)) for frame in frames[1::2]] == ["INITIAL"] + ["OK"] * (len(records) - 1)
    with_numbers = 0
    for kept_record, first, second in zip(records, frames[0::2], frames[1::2]):
        data = bytes(second.data)
        assert not passes(data, DEFAULT_DATA_ID)  # never taken for the other message
        signals = decode(TRACKS_MESSAGE_ID, data)
        assert signals["counter"] == decode(MESSAGE_ID, bytes(first.data))["counter"] == kept_record.seq % 15
        assert signals["status"] == kept_record.status
        if kept_record.status not in ("ok", "late"):
            continue
        with_numbers += 1
        for side, track in kept_record.estimate.tracks.items():
            assert signals[f"friction_{side}"] == pytest.approx(track.friction, abs=0.002)
            # the interval sent holds the computed one, at most a step wider each side
            assert track.lower - 0.004 - 1e-6 <= signals[f"lower_{side}"] <= track.lower + 1e-6
            assert track.upper - 1e-6 <= signals[f"upper_{side}"] <= track.upper + 0.004 + 1e-6
        for bit in range(64):
            damaged = bytearray(data)
            damaged[bit // 8] ^= 1 << (bit % 8)
            assert not passes(bytes(damaged), DEFAULT_TRACKS_DATA_ID), bit
    assert with_numbers >= 3
    # the example frames' two tracks differ: the frame carries each track's own number
    assert any(
        abs(r.estimate.tracks["left"].friction - r.estimate.tracks["right"].friction) > 0.02
        for r in records
        if r.estimate is not None
    )


def stream_command(source_url: str, camera: Path, channel: str, out: Path, *extra: str) -> int:
    from siwnet.commands import stream

    return stream.main(
        [
            source_url,
            "--model",
            str(TRACKS_MODEL),
            "--calib",
            str(camera),
            "--threads",
            "1",
            "--duration",
            "3",
            "--rate",
            "4",
            "-o",
            str(out),
            "-q",
            "--can",
            channel,
            "--can-interface",
            "virtual",
            *extra,
        ]
    )


@pytest.mark.slow
def test_the_command_sends_tracks_only_when_the_camera_file_has_them(mjpeg_server, tmp_path, capsys):
    no_tracks = tmp_path / "no_tracks.yaml"
    no_tracks.write_text(
        "\n".join(line for line in DEFAULT_CAMERA.read_text().splitlines() if "wheel_tracks" not in line) + "\n"
    )
    jpegs = [path.read_bytes() for path in FRAMES]
    seen = {}
    for name, camera in (("tracks", DEFAULT_CAMERA), ("none", no_tracks)):
        channel = f"siwnet-tracks-command-{name}"
        receiver = can.Bus(channel=channel, interface="virtual")
        try:
            with mjpeg_server.MjpegServer(jpegs, fps=10) as server:
                code = stream_command(
                    server.url, camera, channel, tmp_path / f"{name}.jsonl", "--can-tracks-data-id", "0x2222"
                )
            seen[name] = [(frame.arbitration_id, bytes(frame.data)) for frame in received(receiver)]
        finally:
            receiver.shutdown()
        assert code == 0
        records = [json.loads(line) for line in (tmp_path / f"{name}.jsonl").read_text().splitlines()]
        assert len(records) >= 4
        assert [seq for seq, _ in seen[name]].count(MESSAGE_ID) == len(records)
    assert {message_id for message_id, _ in seen["none"]} == {MESSAGE_ID}
    tracks = [data for message_id, data in seen["tracks"] if message_id == TRACKS_MESSAGE_ID]
    assert len(tracks) == len(seen["tracks"]) // 2
    receiver = E2eReceiver(data_id=0x2222)
    assert [receiver.check(data) for data in tracks] == ["INITIAL"] + ["OK"] * (len(tracks) - 1)
    assert all(decode(TRACKS_MESSAGE_ID, data)["friction_left"] is not None for data in tracks[:2])

    with mjpeg_server.MjpegServer(jpegs, fps=10) as server:
        code = stream_command(
            server.url, DEFAULT_CAMERA, "siwnet-tracks-command-same", tmp_path / "same.jsonl", "--can-data-id", "0x3A1"
        )
    assert code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--can-tracks-data-id are both 0x03a1" in error[0]
    assert not (tmp_path / "same.jsonl").exists() or not (tmp_path / "same.jsonl").read_text()
