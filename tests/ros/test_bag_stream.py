"""siwnet-stream BAG: a recorded drive replayed, records stamped with the messages' header stamps."""

from __future__ import annotations

import json
import time

import pytest

from siwnet.commands import stream

pytest.importorskip("mcap_ros2")
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TOPIC = "/camera/image/compressed"
SPACING_NS = 150_000_000


@pytest.fixture
def drive(tmp_path, bag_tools, textured_frame):
    """A ROS 1 bag of 6 frames 150 ms apart; the third's JPEG data is damaged."""
    start = bag_tools.START_NS
    messages = [bag_tools.compressed(TOPIC, start + i * SPACING_NS, textured_frame(140 + i, noise=5)) for i in range(6)]
    messages[2] = bag_tools.compressed(
        TOPIC, start + 2 * SPACING_NS, textured_frame(142, noise=5), damage=lambda data: data[: len(data) // 3]
    )
    return bag_tools.write_bag(tmp_path / "drive", "ros1", messages), [m.stamp_ns for m in messages]


def run(source, calib, out, *extra) -> int:
    return stream.main([str(source), "--int8", "--calib", str(calib), "-o", str(out), "--threads", "1", "-q", *extra])


def test_every_frame_of_a_bag_with_its_stamps_as_capture_times(drive, tmp_path, small_camera_path):
    bag, stamps = drive
    assert run(bag, small_camera_path, tmp_path / "r.jsonl", "--every-frame") == 0
    records = [json.loads(line) for line in (tmp_path / "r.jsonl").read_text().splitlines()]
    assert [r["frame"] for r in records] == list(range(6))
    # Not late for being recorded long ago: the age counts from the reading (late only on a machine
    # too busy to finish a frame within --max-frame-age).
    assert [r["status"] for r in records] == ["ok", "ok", "error", "ok", "ok", "ok"] or all(
        r["status"] in ("ok", "late") for i, r in enumerate(records) if i != 2
    )
    assert all(r["age_ms"] < 60_000 for r in records)
    assert "JPEG" in records[2]["error"] or "truncated" in records[2]["error"].lower()
    assert all(r["time_source"] == "source" for r in records)
    for record, stamp in zip(records, stamps):
        assert record["capture_utc"].startswith(time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(stamp // 10**9)))
        assert record["position_s"] == pytest.approx((stamp - stamps[0]) / 1e9)


def test_a_bag_replayed_into_mcap_keeps_each_stamp_to_the_nanosecond(drive, tmp_path, small_camera_path):
    bag, stamps = drive
    out = tmp_path / "r.mcap"
    began = time.monotonic()
    assert run(bag, small_camera_path, out, "--every-frame", "--realtime", "--out-topic", "/friction") == 0
    assert time.monotonic() - began >= 5 * SPACING_NS / 1e9 * 0.9  # paced as recorded
    with open(out, "rb") as file:
        decoded = [
            (channel.topic, message.log_time, ros)
            for _, channel, message, ros in make_reader(
                file, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages()
        ]
    assert [topic for topic, _, _ in decoded] == ["/friction"] * 6
    assert [log_time for _, log_time, _ in decoded] == stamps
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, m in decoded] == stamps
    assert [m.status == 2 for _, _, m in decoded] == [False, False, True, False, False, False]
    assert all(m.status in (0, 1) for i, (_, _, m) in enumerate(decoded) if i != 2)
    assert all(m.header.frame_id == "front_camera" for _, _, m in decoded)
    before = out.read_bytes()  # a second run never appends to it, nor replaces it
    assert run(bag, small_camera_path, out, "--every-frame") == 2
    assert out.read_bytes() == before


def test_a_bag_source_that_cannot_be_used_is_refused_in_one_line(
    tmp_path, bag_tools, textured_frame, small_camera_path, capsys
):
    two = bag_tools.write_bag(
        tmp_path / "two",
        "ros2-mcap",
        [bag_tools.compressed(TOPIC, 1, textured_frame(150)), bag_tools.raw("/raw", 2, textured_frame(151))],
    )
    assert run(two, small_camera_path, tmp_path / "r.jsonl") == 2
    assert "2 image topics" in capsys.readouterr().err
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\n" + bytes(100))
    assert run(broken, small_camera_path, tmp_path / "r.jsonl") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot read the bag" in err
