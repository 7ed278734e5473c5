"""E2E Profile 1 on SIWNET_FRICTION, held to autosar-e2e's own check on frames captured from a stream."""

import pytest

from siwnet.runtime.estimate import Estimate
from siwnet.stream.can_output import DBC_PATH, DEFAULT_DATA_ID, MESSAGE_ID, CanOutput, check_data_id, protected_frame
from siwnet.stream.can_receiver import E2eReceiver
from siwnet.stream.records import StreamRecord
from siwnet.stream.sources import open_source

can = pytest.importorskip("can")
cantools = pytest.importorskip("cantools")
e2e_p01 = pytest.importorskip("e2e.p01", reason="autosar-e2e (the [can] extra) is not installed")


def passes(data: bytes, data_id: int = DEFAULT_DATA_ID) -> bool:
    return e2e_p01.e2e_p01_check(bytearray(data), data_id, data_id_mode=e2e_p01.E2E_P01_DATAID_BOTH)


def record(seq: int, friction: float = 0.5) -> StreamRecord:
    return StreamRecord(
        seq=seq,
        status="ok",
        frame=seq,
        capture_utc="2026-12-16T10:00:00.000000Z",
        capture_mono=1.0,
        time_source="arrival",
        position_s=None,
        estimate=Estimate(friction, 0.05, friction - 0.1, friction + 0.1, 0.4),
        age_ms=40.0,
        dropped=0,
    )


def capture_frames(
    mjpeg_server, small_jpegs, small_estimator, stream_run, channel: str, count: int, data_id: int = DEFAULT_DATA_ID
) -> list[bytes]:
    receiver = can.Bus(channel=channel, interface="virtual")
    output = CanOutput(channel, "virtual", data_id)
    try:
        with mjpeg_server.MjpegServer(small_jpegs, fps=30) as server:
            run = stream_run(small_estimator, open_source(server.url), outputs=[output], rate_hz=20)
            run.wait_for(lambda records: len(records) >= count)
            run.stop()
        frames = []
        while (frame := receiver.recv(timeout=0.5)) is not None:
            assert frame.arbitration_id == MESSAGE_ID and frame.dlc == 8
            frames.append(bytes(frame.data))
    finally:
        output.close()
        receiver.shutdown()
    assert len(frames) == len(run.records) >= count
    return frames


def test_every_sent_frame_passes_and_every_single_bit_flip_fails(
    mjpeg_server, small_jpegs, small_estimator, stream_run
):
    frames = capture_frames(mjpeg_server, small_jpegs, small_estimator, stream_run, "siwnet-e2e-flips", 6)
    assert all(passes(frame) for frame in frames)
    message = cantools.database.load_file(str(DBC_PATH)).get_message_by_frame_id(MESSAGE_ID)
    assert len({message.decode(frame)["COUNTER"] for frame in frames}) == min(len(frames), 15)
    for frame in frames:
        for bit in range(64):
            damaged = bytearray(frame)
            damaged[bit // 8] ^= 1 << (bit % 8)
            assert not passes(bytes(damaged)), (frame.hex(), bit)
            assert E2eReceiver().check(bytes(damaged)) == "WRONGCRC"


def test_another_data_id_is_refused_and_the_option_sets_it(mjpeg_server, small_jpegs, small_estimator, stream_run):
    frames = capture_frames(mjpeg_server, small_jpegs, small_estimator, stream_run, "siwnet-e2e-id", 3, data_id=0x1234)
    assert all(passes(frame, 0x1234) and not passes(frame, DEFAULT_DATA_ID) for frame in frames)
    with pytest.raises(ValueError, match="0 to 65535"):
        check_data_id(0x10000)


def test_the_dbc_names_the_profile_and_gives_the_default_data_id():
    database = cantools.database.load_file(str(DBC_PATH))
    message = database.get_message_by_frame_id(MESSAGE_ID)
    attributes = {name: attribute.value for name, attribute in message.dbc.attributes.items()}
    assert attributes == {"E2E_Profile": "AUTOSAR E2E Profile 1", "E2E_DataID": DEFAULT_DATA_ID, "LayoutVersion": 2}
    assert "AUTOSAR E2E Profile 1" in message.comment and f"{DEFAULT_DATA_ID}" in message.comment
    crc, counter = message.get_signal_by_name("CRC"), message.get_signal_by_name("COUNTER")
    assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4)


def test_the_counter_state_machine_sees_repeated_and_skipped_frames():
    frames = [protected_frame(record(seq)) for seq in range(40)]
    assert all(passes(frame) for frame in frames)
    receiver = E2eReceiver()
    # in order across two wraps of the counter (0-14), then a repeat, a skip, a longer gap
    statuses = [receiver.check(frame) for frame in frames[:32]]
    assert statuses == ["INITIAL"] + ["OK"] * 31
    assert receiver.check(frames[31]) == "REPEATED"
    assert receiver.check(frames[33]) == "WRONGSEQUENCE"  # frame 32 lost
    assert receiver.check(frames[34]) == "OK"
    tolerant = E2eReceiver(max_delta_counter=3)
    assert [tolerant.check(frames[seq]) for seq in (0, 1, 3, 6, 6, 11)] == [
        "INITIAL",
        "OK",
        "OKSOMELOST",
        "OKSOMELOST",
        "REPEATED",
        "WRONGSEQUENCE",
    ]


def test_a_frame_of_the_first_layout_is_refused():
    """A receiver of layout 2 never takes a layout-1 frame (no CRC) for a valid one."""
    numbers = 500 | 400 << 10 | 600 << 20 | 50 << 30 | 0 << 40 | 3 << 44 | 4 << 48
    assert not passes(numbers.to_bytes(8, "little"))


@pytest.mark.slow
def test_the_command_protects_its_frames_with_the_data_id_given(mjpeg_server, small_jpegs, small_camera_path, tmp_path):
    import json

    from siwnet.commands import stream
    from siwnet.models import DEFAULT_INT8_MODEL

    out = tmp_path / "records.jsonl"
    receiver = can.Bus(channel="siwnet-e2e-command", interface="virtual")
    try:
        with mjpeg_server.MjpegServer(small_jpegs, fps=10) as server:
            assert (
                stream.main(
                    [
                        server.url,
                        "--model",
                        str(DEFAULT_INT8_MODEL),
                        "--calib",
                        str(small_camera_path),
                        "--threads",
                        "1",
                        "--duration",
                        "2",
                        "-o",
                        str(out),
                        "-q",
                        "--can",
                        "siwnet-e2e-command",
                        "--can-interface",
                        "virtual",
                        "--can-data-id",
                        "0x1234",
                    ]
                )
                == 0
            )
        frames = []
        while (frame := receiver.recv(timeout=0.5)) is not None:
            frames.append(bytes(frame.data))
    finally:
        receiver.shutdown()
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(frames) == len(records) >= 5
    e2e = E2eReceiver(data_id=0x1234)
    assert [e2e.check(frame) for frame in frames] == ["INITIAL"] + ["OK"] * (len(frames) - 1)
    # not under the default data ID: CRC8 is affine, so another data ID shifts every CRC by one constant
    assert not any(passes(frame) for frame in frames)
