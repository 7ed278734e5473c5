"""siwnet-infer -o FILE.mcap: RoadFriction messages read back with the mcap library."""

from __future__ import annotations

import csv
import fcntl
import math
import time

import cv2
import numpy as np
import pytest

from siwnet.commands import infer

pytest.importorskip("mcap_ros2")
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

TOPIC = "/camera/image/compressed"
FIELDS = ("friction", "sigma", "lower", "upper", "grip")


def run(paths, model, calib, out, *extra) -> int:
    return infer.main(
        [*map(str, paths), "--model", str(model), "--calib", str(calib), "-o", str(out), "--no-progress", *extra]
    )


def read_mcap(path) -> list[tuple]:
    """(topic, schema name, schema encoding, message encoding, log time, decoded message) per message."""
    with open(path, "rb") as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory()])
        return [
            (channel.topic, schema.name, schema.encoding, channel.message_encoding, message.log_time, decoded)
            for schema, channel, message, decoded in reader.iter_decoded_messages()
        ]


def test_rows_become_road_friction_messages_stamped_with_their_frames(
    tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path
):
    start = bag_tools.START_NS
    frame = textured_frame(100, noise=5)
    messages = [
        bag_tools.compressed(TOPIC, start + i * 100_000_000, textured_frame(101 + i, noise=5)) for i in range(3)
    ]
    messages.insert(1, bag_tools.compressed(TOPIC, start + 50_000_000, frame, damage=lambda data: b"garbage"))
    bag = bag_tools.write_bag(tmp_path / "drive", "ros2-mcap", messages)
    assert run([bag], onnx_model_path, small_camera_path, tmp_path / "r.csv") == 1
    assert run([bag], onnx_model_path, small_camera_path, tmp_path / "r.mcap") == 1
    with open(tmp_path / "r.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    got = read_mcap(tmp_path / "r.mcap")
    assert len(got) == len(rows) == 4
    for row, message, (topic, schema, encoding, message_encoding, log_time, decoded) in zip(rows, messages, got):
        assert (topic, schema, encoding, message_encoding) == (
            "/road/friction",
            "siwnet_msgs/msg/RoadFriction",
            "ros2msg",
            "cdr",
        )
        stamp = decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec
        assert stamp == log_time == message.stamp_ns
        assert decoded.header.frame_id == "front_camera"
        assert decoded.interval_level == pytest.approx(0.9)
        if row["status"] == "ok":
            assert (decoded.status, decoded.reason) == (0, "")
            for name in FIELDS:
                assert getattr(decoded, name) == pytest.approx(float(row[name]), abs=1e-6)
        else:
            assert decoded.status == 2 and decoded.reason == row["error"] and decoded.reason
            assert all(math.isnan(getattr(decoded, name)) for name in FIELDS)


def test_with_images_adds_the_annotated_frames_and_out_topic_renames(
    tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path
):
    start = bag_tools.START_NS
    bag = bag_tools.write_bag(
        tmp_path / "drive",
        "ros1",
        [bag_tools.compressed(TOPIC, start + i * 100_000_000, textured_frame(110 + i, noise=5)) for i in range(2)],
    )
    out = tmp_path / "out" / "f.mcap"
    assert run([bag], onnx_model_path, small_camera_path, out, "--with-images", "--out-topic", "/vehicle/grip") == 0
    got = read_mcap(out)
    friction = [entry for entry in got if entry[0] == "/vehicle/grip"]
    images = [entry for entry in got if entry[0] == "/vehicle/grip/annotated"]
    assert len(friction) == len(images) == 2
    for (_, _, _, _, stamp, _), (_, schema, _, _, image_stamp, image) in zip(friction, images):
        assert schema == "sensor_msgs/msg/CompressedImage" and image_stamp == stamp and image.format == "jpeg"
        picture = cv2.imdecode(np.frombuffer(bytes(image.data), np.uint8), cv2.IMREAD_COLOR)
        assert picture is not None and picture.shape[0] > 288  # the frame with the BEV and gauge beside it


def test_image_files_get_their_modification_times_as_stamps(tmp_path, write_frames, onnx_model_path, small_camera_path):
    import os

    files = write_frames(tmp_path / "frames", 2, seed=120)
    for index, path in enumerate(files):
        os.utime(path, ns=(1_600_000_000_000_000_000 + index, 1_600_000_000_000_000_000 + index))
    assert run(files, onnx_model_path, small_camera_path, tmp_path / "r.mcap") == 0
    assert [entry[4] for entry in read_mcap(tmp_path / "r.mcap")] == [
        1_600_000_000_000_000_000,
        1_600_000_000_000_000_001,
    ]


def test_an_output_that_must_not_be_written_is_refused_and_left_as_it_was(
    tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path, capsys
):
    bag = bag_tools.write_bag(tmp_path / "drive", "mcap-file", [bag_tools.compressed(TOPIC, 1, textured_frame(130))])
    results = tmp_path / "results.mcap"
    results.write_text("image,status,friction,sigma,lower,upper,grip,error\n")
    assert run([bag], onnx_model_path, small_camera_path, results) == 2
    assert "is not an MCAP file; it is left as it was" in capsys.readouterr().err
    assert results.read_text().startswith("image,status")
    before = bag.read_bytes()
    assert run([bag], onnx_model_path, small_camera_path, bag) == 2
    assert "is one of the inputs" in capsys.readouterr().err and bag.read_bytes() == before
    locked = tmp_path / "locked.mcap"
    with open(locked, "wb") as holder:
        fcntl.flock(holder, fcntl.LOCK_EX)
        assert run([bag], onnx_model_path, small_camera_path, locked) == 2
        assert "locked" in capsys.readouterr().err
    assert run([bag], onnx_model_path, small_camera_path, tmp_path / "x.mcap", "--resume") == 2
    assert "written whole" in capsys.readouterr().err
    assert run([bag], onnx_model_path, small_camera_path, tmp_path / "x.csv", "--with-images") == 2
    assert "MCAP output" in capsys.readouterr().err


def test_an_open_chunk_is_closed_within_a_second_without_another_message(tmp_path):
    """A message written and then nothing more (a slow --rate) is readable from the file half a second later,
    before the file is closed: what a kill at that moment would leave."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    from siwnet.ros.mcap_output import CHUNK_INTERVAL_S, McapFile

    def messages_on_disk() -> int:
        with open(path, "rb") as file:
            count = 0
            try:
                for record in StreamReader(file).records:
                    count += isinstance(record, Message)
            except EndOfFile:
                pass
            return count

    path = tmp_path / "slow.mcap"
    mcap = McapFile(path, replace=False)
    try:
        mcap.write_friction(1_000_000_000, "", "stale", None, 0.9, "no frame for 1.0 s")
        assert messages_on_disk() == 0  # in the open chunk
        time.sleep(CHUNK_INTERVAL_S * 2 + 0.2)
        assert messages_on_disk() == 1
    finally:
        mcap.close()
    assert messages_on_disk() == 1
