"""siwnet-infer on bags written by rosbags: every bag kind and image message type, rows like files'."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from siwnet.commands import infer

TOPIC = "/camera/image/compressed"


def rows(path) -> list[dict]:
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def numbers(row: dict) -> list[float]:
    return [float(row[name]) for name in ("friction", "sigma", "lower", "upper", "grip")]


def run(paths, model, calib, out, *extra) -> int:
    return infer.main(
        [*map(str, paths), "--model", str(model), "--calib", str(calib), "-o", str(out), "--no-progress", *extra]
    )


@pytest.mark.parametrize("kind", ["ros1", "ros2-sqlite3", "ros2-mcap", "mcap-file", "db3-file"])
@pytest.mark.slow
def test_a_bag_gives_the_rows_of_the_same_frames_as_files(
    kind, tmp_path, bag_tools, write_frames, onnx_model_path, small_camera_path, capsys
):
    files = write_frames(tmp_path / "frames", 4, seed=20, noise=6)
    # Logged 20 ms after their header stamps: the rows carry the header stamp, in bag order.
    stamps = [bag_tools.START_NS + offset for offset in (0, 100_000_000, 200_000_000, 300_000_001)]
    messages = [bag_tools.compressed(TOPIC, stamp, path.read_bytes()) for stamp, path in zip(stamps, files)]
    for message in messages:
        message.log_ns = message.stamp_ns + 20_000_000
    bag = bag_tools.write_bag(tmp_path / "drive", kind, messages)
    assert run(files, onnx_model_path, small_camera_path, tmp_path / "files.csv") == 0
    assert run([bag], onnx_model_path, small_camera_path, tmp_path / "bag.csv") == 0
    from_files, from_bag = rows(tmp_path / "files.csv"), rows(tmp_path / "bag.csv")
    assert [row["image"] for row in from_bag] == [f"{bag}:{TOPIC}@{stamp}" for stamp in stamps]
    for file_row, bag_row in zip(from_files, from_bag):
        assert bag_row["status"] == "ok"
        assert numbers(bag_row) == pytest.approx(numbers(file_row), abs=1e-6)
    assert "4 ok, 0 failed" in capsys.readouterr().err


@pytest.mark.parametrize("encoding", ["bgr8", "rgb8", "bgra8", "rgba8", "mono8"])
@pytest.mark.slow
def test_raw_images_of_every_8_bit_encoding_equal_the_lossless_file(
    encoding, tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path
):
    frame = textured_frame(31, noise=5)
    picture = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if encoding == "mono8" else frame
    assert cv2.imwrite(str(tmp_path / "frame.png"), picture)
    # A step longer than the row (padding at the end of each row), as some drivers publish.
    bag = bag_tools.write_bag(
        tmp_path / "raw", "ros2-mcap", [bag_tools.raw("/camera/image_raw", bag_tools.START_NS, frame, encoding, pad=16)]
    )
    assert run([tmp_path / "frame.png"], onnx_model_path, small_camera_path, tmp_path / "file.csv") == 0
    assert run([bag], onnx_model_path, small_camera_path, tmp_path / "bag.csv") == 0
    (file_row,), (bag_row,) = rows(tmp_path / "file.csv"), rows(tmp_path / "bag.csv")
    assert numbers(bag_row) == pytest.approx(numbers(file_row), abs=1e-6)


def test_messages_that_give_no_frame_get_error_rows_and_the_rest_are_kept(
    tmp_path, bag_tools, textured_frame, onnx_model_path, small_camera_path
):
    frame = textured_frame(40, noise=5)
    start = bag_tools.START_NS
    topic = "/camera/image_raw"
    bayer = bag_tools.raw(topic, start + 2, frame[:, :, 1].copy(), "mono8")
    bayer.fields["encoding"] = "bayer_rggb8"
    sixteen = bag_tools.raw(topic, start + 3, frame, "bgr8")
    sixteen.fields.update(encoding="bgr16", step=frame.shape[1] * 6, data=np.repeat(frame, 2, axis=2).tobytes())
    short = bag_tools.raw(topic, start + 4, frame, "bgr8")
    short.fields["data"] = short.fields["data"][: len(short.fields["data"]) // 2]
    other_camera = bag_tools.raw(topic, start + 5, cv2.resize(frame, (640, 360)), "bgr8")
    messages = [
        bag_tools.raw(topic, start + 1, frame, "bgr8"),
        bayer,
        sixteen,
        short,
        other_camera,
        bag_tools.raw(topic, start + 7, frame, "rgb8"),
    ]
    undecodable = bag_tools.Message(topic, "sensor_msgs/msg/Image", start + 8, {}, raw=b"\x00\x01\x00\x00\xff\xff")
    messages.append(undecodable)
    bag = bag_tools.write_bag(tmp_path / "mixed", "ros2-sqlite3", messages)
    assert run([bag], onnx_model_path, small_camera_path, tmp_path / "r.csv") == 1
    got = rows(tmp_path / "r.csv")
    assert [row["status"] for row in got] == ["ok", "error", "error", "error", "error", "ok", "error"]
    errors = [row["error"] for row in got]
    assert "raw Bayer data" in errors[1] and "demosaic" in errors[1]
    assert "16 bits per channel" in errors[2]
    assert "cut short" in errors[3]
    assert "640x360 but the calibration is for 480x288" in errors[4]
    assert "cannot be deserialized" in errors[6]
    assert numbers(got[0]) == pytest.approx(numbers(got[5]), abs=1e-6)  # bgr8 and rgb8 of one frame

    spoilt = bag_tools.write_bag(
        tmp_path / "spoilt",
        "ros1",
        [
            bag_tools.compressed(TOPIC, start, frame),
            bag_tools.compressed(TOPIC, start + 1, frame, damage=lambda data: data[:600] + bytes(2000) + data[2600:]),
            bag_tools.compressed(TOPIC, start + 2, frame, damage=lambda data: b"not an image at all"),
        ],
    )
    assert run([spoilt], onnx_model_path, small_camera_path, tmp_path / "s.csv") == 1
    got = rows(tmp_path / "s.csv")
    assert [row["status"] for row in got] == ["ok", "error", "error"]
    assert got[1]["error"] and got[2]["error"]
