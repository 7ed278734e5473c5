"""siwnet_msgs/msg/RoadFrictionTracks: its definition, and the messages siwnet-infer and siwnet-stream
write beside RoadFriction in MCAP, read back with the mcap library and with rosbags."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands import infer, stream
from siwnet.models import TRACKS_MODEL
from siwnet.ros import road_friction, road_friction_tracks
from siwnet.runtime.estimate import Estimate

pytest.importorskip("mcap_ros2")
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

REPO = Path(__file__).resolve().parents[2]
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))
TOPIC = "/camera/image/compressed"
TRACK_FIELDS = ("friction", "sigma", "lower", "upper")
DEFINITION = """\
# Road surface friction per wheel track from one camera frame (SIWNet), beside RoadFriction.
uint8 STATUS_OK=0
uint8 STATUS_LATE=1
uint8 STATUS_ERROR=2
uint8 STATUS_STALE=3
std_msgs/Header header   # the stamp and frame_id of the frame's RoadFriction
string[] track           # the wheel tracks (left, right); the arrays below follow this order
float32[] friction       # f in [0, 1] per track; NaN unless status is OK or LATE
float32[] sigma
float32[] lower          # the highest-density interval at interval_level
float32[] upper
float32 interval_level
uint8 status             # RoadFriction's; ERROR also when a result has no track numbers
string reason            # empty when status is OK
"""


def read_mcap(path) -> list[tuple]:
    """(topic, schema name, sequence, log time, decoded message) per message, in file order."""
    with open(path, "rb") as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory()])
        return [
            (channel.topic, schema.name, message.sequence, message.log_time, decoded)
            for schema, channel, message, decoded in reader.iter_decoded_messages()
        ]


def stamp_of(decoded) -> int:
    return decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec


@pytest.fixture(scope="module")
def camera_without_tracks(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("camera") / "no_tracks.yaml"
    path.write_text(
        "\n".join(line for line in DEFAULT_CAMERA.read_text().splitlines() if "wheel_tracks" not in line) + "\n"
    )
    return path


@pytest.fixture(scope="module")
def drive(tmp_path_factory, bag_tools) -> tuple[Path, list]:
    """A ROS 2 MCAP bag of the example frames (the bundled camera's) with one damaged message."""
    start = bag_tools.START_NS
    messages = [
        bag_tools.compressed(TOPIC, start + i * 100_000_000, path.read_bytes()) for i, path in enumerate(FRAMES)
    ]
    messages.insert(
        2, bag_tools.compressed(TOPIC, start + 150_000_000, FRAMES[0].read_bytes(), damage=lambda data: data[:2000])
    )
    bag = bag_tools.write_bag(tmp_path_factory.mktemp("drive") / "drive", "ros2-mcap", messages)
    return bag, messages


def infer_run(inputs, camera, out, *extra) -> int:
    return infer.main(
        [*map(str, inputs), "--model", str(TRACKS_MODEL), "--calib", str(camera), "-o", str(out), "--no-progress", "-q"]
        + list(extra)
    )


def test_the_definition_is_the_documented_one_in_both_places():
    assert road_friction_tracks.definition() == DEFINITION
    assert (REPO / "siwnet_msgs" / "msg" / "RoadFrictionTracks.msg").read_text() == DEFINITION
    assert "msg/RoadFrictionTracks.msg" in (REPO / "siwnet_msgs" / "CMakeLists.txt").read_text()
    assert DEFINITION in (REPO / "docs" / "ros.md").read_text()
    for name, value in road_friction.STATUSES.items():
        assert f"uint8 STATUS_{name.upper()}={value}" in DEFINITION


def test_the_schema_parses_and_a_result_without_track_numbers_is_an_error():
    from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

    name, schema = road_friction_tracks.TYPE_NAME, road_friction_tracks.schema_text()
    encode, decode = serialize_dynamic(name, schema)[name], generate_dynamic(name, schema)[name]
    tracks = {"left": Estimate(0.2, 0.1, 0.05, 0.4, 0.2), "right": Estimate(0.7, 0.05, 0.6, 0.8, 0.6)}
    estimate = Estimate(0.45, 0.1, 0.3, 0.6, 0.42, tracks)
    back = decode(encode(road_friction_tracks.road_friction_tracks(7, "cam", "late", estimate, ("left", "right"), 0.9)))
    assert (back.header.stamp.nanosec, back.header.frame_id, back.track) == (7, "cam", ["left", "right"])
    assert back.friction == pytest.approx([0.2, 0.7]) and back.upper == pytest.approx([0.4, 0.8])
    assert back.status == road_friction.STATUS_LATE and back.reason == ""
    # a fused result has the whole ROI's numbers only: they are never sent as a track's
    fused = road_friction_tracks.road_friction_tracks(
        7, "", "ok", Estimate(0.45, 0.1, 0.3, 0.6, 0.42), ("left", "right"), 0.9
    )
    back = decode(encode(fused))
    assert back.status == road_friction.STATUS_ERROR and "no per-track numbers" in back.reason
    assert len(back.friction) == 2 and all(math.isnan(value) for value in back.friction + back.lower)


def test_siwnet_infer_writes_tracks_beside_road_friction_from_a_bag(tmp_path, drive):
    bag, messages = drive
    assert infer_run([bag], DEFAULT_CAMERA, tmp_path / "r.csv") == 1  # the damaged message is an error row
    assert infer_run([bag], DEFAULT_CAMERA, tmp_path / "r.mcap") == 1
    with open(tmp_path / "r.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    got = read_mcap(tmp_path / "r.mcap")
    assert len(got) == 2 * len(rows) == 2 * len(messages)
    friction, tracks = got[0::2], got[1::2]
    assert {(topic, schema) for topic, schema, *_ in friction} == {("/road/friction", road_friction.TYPE_NAME)}
    assert {(topic, schema) for topic, schema, *_ in tracks} == {
        ("/road/friction/tracks", road_friction_tracks.TYPE_NAME)
    }
    for row, message, whole, track in zip(rows, messages, friction, tracks):
        _, _, sequence, log_time, decoded = track
        assert (sequence, log_time) == whole[2:4]  # paired with its RoadFriction
        assert stamp_of(decoded) == log_time == message.stamp_ns and decoded.header.frame_id == "front_camera"
        assert decoded.track == ["left", "right"] and decoded.interval_level == pytest.approx(0.9)
        if row["status"] == "ok":
            assert (decoded.status, decoded.reason) == (0, "")
            for field in TRACK_FIELDS:
                expected = [float(row[f"{field}_left"]), float(row[f"{field}_right"])]
                assert getattr(decoded, field) == pytest.approx(expected, abs=1e-6)
        else:
            assert decoded.status == 2 and decoded.reason == row["error"] == whole[4].reason and decoded.reason
            assert all(math.isnan(value) for field in TRACK_FIELDS for value in getattr(decoded, field))
    assert sum(row["status"] == "ok" for row in rows) == len(FRAMES)
    assert any(abs(d.friction[0] - d.friction[1]) > 0.02 for *_, d in tracks if d.status == 0)

    # rosbags reads the file as a bag: both types from the file's own schemas
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "r.mcap"]) as reader:
        connections = {c.topic: c.msgtype for c in reader.connections}
        assert connections == {
            "/road/friction": road_friction.TYPE_NAME,
            "/road/friction/tracks": road_friction_tracks.TYPE_NAME,
        }
        read = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.msgtype == road_friction_tracks.TYPE_NAME
        ]
    assert len(read) == len(tracks)
    for by_rosbags, (*_, by_mcap) in zip(read, tracks):
        assert list(by_rosbags.track) == by_mcap.track and by_rosbags.status == by_mcap.status
        for field in TRACK_FIELDS:  # NaN where the mcap library reads NaN
            np.testing.assert_array_equal(getattr(by_rosbags, field), np.float32(getattr(by_mcap, field)))


def test_a_camera_without_tracks_writes_what_it_wrote_before(tmp_path, drive, camera_without_tracks):
    bag, messages = drive
    assert infer_run([bag], camera_without_tracks, tmp_path / "r.mcap") == 1
    got = read_mcap(tmp_path / "r.mcap")
    assert [(topic, schema, sequence) for topic, schema, sequence, *_ in got] == [
        ("/road/friction", road_friction.TYPE_NAME, k) for k in range(len(messages))
    ]
    with open(tmp_path / "r.mcap", "rb") as file:
        summary = make_reader(file).get_summary()
    assert {schema.name for schema in summary.schemas.values()} == {road_friction.TYPE_NAME}


def test_siwnet_stream_writes_tracks_beside_each_record(tmp_path, drive):
    bag, messages = drive
    out = tmp_path / "s.mcap"
    args = [str(bag), "--model", str(TRACKS_MODEL), "--calib", str(DEFAULT_CAMERA), "--every-frame", "--threads", "1"]
    assert stream.main(args + ["-o", str(out), "-q", "--out-topic", "/vehicle/friction"]) == 0
    got = read_mcap(out)
    friction = [entry for entry in got if entry[0] == "/vehicle/friction"]
    tracks = [entry for entry in got if entry[0] == "/vehicle/friction/tracks"]
    assert len(friction) == len(tracks) == len(messages) and len(got) == 2 * len(messages)
    for whole, track in zip(friction, tracks):
        assert track[2:4] == whole[2:4] and stamp_of(track[4]) == stamp_of(whole[4])
        assert track[4].status == whole[4].status
    assert [stamp_of(t[4]) for t in tracks] == [m.stamp_ns for m in messages]
    ok = [t[4] for t in tracks if t[4].status == 0]
    assert len(ok) == len(FRAMES)
    for decoded in ok:
        assert all(lo <= f <= up for lo, f, up in zip(decoded.lower, decoded.friction, decoded.upper))
    assert sum(t[4].status == 2 for t in tracks) == 1


def test_foxglove_reader_reads_the_tracks_in_javascript(tmp_path, drive, foxglove_mcap_reader):
    """examples/mcap_reader (Foxglove's @mcap/core): both types, the tracks equal to the CSV's columns."""
    foxglove_mcap_reader.skip_if_missing()
    bag, messages = drive
    assert infer_run([bag], DEFAULT_CAMERA, tmp_path / "r.csv") == 1
    assert infer_run([bag], DEFAULT_CAMERA, tmp_path / "r.mcap") == 1
    with open(tmp_path / "r.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    lines, end = foxglove_mcap_reader.read(tmp_path / "r.mcap")
    assert end["complete"] and len(lines) == 2 * len(messages)
    friction, tracks = lines[0::2], lines[1::2]
    assert {line["type"] for line in friction} == {road_friction.TYPE_NAME}
    assert {(line["type"], line["topic"]) for line in tracks} == {
        (road_friction_tracks.TYPE_NAME, "/road/friction/tracks")
    }
    for row, whole, track in zip(rows, friction, tracks):
        assert track["sequence"] == whole["sequence"] and track["stamp"] == whole["stamp"]
        assert track["track"] == ["left", "right"] and track["interval_level"] == pytest.approx(0.9)
        if row["status"] == "ok":
            assert (track["status"], track["reason"]) == (0, "")
            for field in TRACK_FIELDS:
                expected = [float(row[f"{field}_left"]), float(row[f"{field}_right"])]
                assert track[field] == pytest.approx(expected, abs=1e-6)
        else:  # NaN in the message: null in JSON
            assert track["status"] == 2 and track["reason"] == row["error"]
            assert all(value is None for field in TRACK_FIELDS for value in track[field])
