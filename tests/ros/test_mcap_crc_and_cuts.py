"""siwnet-infer on MCAP files cut short (a recorder that was killed): chunk CRCs checked, and the
complete messages of a chunk cut in two (uncompressed, zstd, lz4) read, through the command."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mcap")

from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from siwnet.models import DEFAULT_INT8_MODEL

TOPIC = "/camera/image_raw"
START_NS = 1_700_000_000_000_000_000
STORE = get_typestore(Stores.ROS2_HUMBLE)
INFER = str(Path(sys.executable).with_name("siwnet-infer"))


def image_message(frame, stamp_ns: int) -> bytes:
    types = STORE.types
    height, width = frame.shape[:2]
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
        frame_id="front_camera",
    )
    message = types["sensor_msgs/msg/Image"](
        header=header,
        height=height,
        width=width,
        encoding="bgr8",
        is_bigendian=0,
        step=width * 3,
        data=frame.reshape(-1),
    )
    return bytes(STORE.serialize_cdr(message, "sensor_msgs/msg/Image"))


def write_mcap(path: Path, frames, compression: CompressionType, chunk_size: int) -> list[bytes]:
    """An MCAP file as a ROS 2 recorder writes it (chunks with CRCs); the messages' bytes."""
    messages = [image_message(frame, START_NS + i * 100_000_000) for i, frame in enumerate(frames)]
    with open(path, "wb") as file:
        writer = Writer(file, chunk_size=chunk_size, compression=compression)
        writer.start(profile="ros2")
        definition = STORE.generate_msgdef("sensor_msgs/msg/Image", ros_version=2)[0]
        schema = writer.register_schema("sensor_msgs/msg/Image", "ros2msg", definition.encode())
        channel = writer.register_channel(TOPIC, "cdr", schema)
        for i, data in enumerate(messages):
            writer.add_message(channel, START_NS + i * 100_000_000, data, START_NS + i * 100_000_000)
        writer.finish()
    return messages


def infer(path: Path, camera: Path, out: Path) -> tuple[subprocess.CompletedProcess, list[dict]]:
    done = subprocess.run(
        [
            INFER,
            str(path),
            "--model",
            str(DEFAULT_INT8_MODEL),
            "--calib",
            str(camera),
            "-o",
            str(out),
            "--no-progress",
            "--threads",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    with open(out, newline="") as file:
        return done, list(csv.DictReader(file))


def name(path: Path, index: int) -> str:
    return f"{path}:{TOPIC}@{START_NS + index * 100_000_000}"


@pytest.mark.slow
def test_damaged_pixels_in_a_chunk_of_a_cut_file_are_an_error_row_and_the_rest_is_kept(
    tmp_path, textured_frame, small_camera_path
):
    """Before: the damaged message gave an `ok` row with another friction (no CRC was checked)."""
    frames = [textured_frame(70 + i, noise=20) for i in range(4)]
    clean = tmp_path / "clean.mcap"
    messages = write_mcap(clean, frames, CompressionType.NONE, chunk_size=1)  # one message per chunk
    _, expected = infer(clean, small_camera_path, tmp_path / "clean.csv")
    assert [row["status"] for row in expected] == ["ok"] * 4

    data = bytearray(clean.read_bytes())
    # The recorder was killed inside the last chunk (no summary, no footer), and the second
    # message's chunk was damaged on the way: a band of pixels in the road ROI zeroed.
    cut = data.index(messages[3]) + len(messages[3]) // 2
    where = data.index(messages[1]) + len(messages[1]) // 2
    data[where : where + 20_000] = bytes(20_000)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data[:cut]))
    done, got = infer(damaged, small_camera_path, tmp_path / "damaged.csv")
    assert done.returncode == 1, done.stderr
    assert [row["image"] for row in got] == [
        name(damaged, 0),
        name(damaged, 1),
        name(damaged, 2),
        f"{damaged}:{TOPIC}@damaged",
    ]
    assert [row["status"] for row in got] == ["ok", "error", "ok", "error"]
    assert "fails its CRC check" in got[1]["error"] and got[1]["friction"] == ""
    assert "cut short" in got[3]["error"]
    for index in (0, 2):  # the undamaged chunks' frames give the clean file's numbers
        assert got[index]["friction"] == expected[index]["friction"]
    # The same damage in a complete file: rosbags stops at the damaged chunk, the rest is read as above.
    complete = tmp_path / "complete.mcap"
    complete.write_bytes(bytes(data))
    done, got = infer(complete, small_camera_path, tmp_path / "complete.csv")
    assert [row["status"] for row in got] == ["ok", "error", "ok", "ok"] and done.returncode == 1
    assert "fails its CRC check" in got[1]["error"] and got[3]["friction"] == expected[3]["friction"]


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD, CompressionType.LZ4])
def test_a_file_cut_inside_its_first_chunk_gives_the_complete_messages_and_a_damaged_row(
    tmp_path, textured_frame, small_camera_path, compression
):
    """Before: "no image topics in the bag (its topics: none)", exit 2, no rows."""
    frames = [textured_frame(80 + i, noise=20) for i in range(5)]
    whole = tmp_path / "whole.mcap"
    write_mcap(whole, frames, compression, chunk_size=1 << 30)  # one chunk holds everything
    _, expected = infer(whole, small_camera_path, tmp_path / "whole.csv")
    assert len(expected) == 5
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.7)])
    done, got = infer(cut, small_camera_path, tmp_path / "cut.csv")
    assert done.returncode == 1, done.stderr
    kept = len(got) - 1
    assert kept >= 2, got  # 70% of the chunk holds at least 2 of the 5 messages whole
    assert [row["image"] for row in got] == [name(cut, i) for i in range(kept)] + [f"{cut}:{TOPIC}@damaged"]
    assert [row["friction"] for row in got[:kept]] == [row["friction"] for row in expected[:kept]]
    assert all(row["status"] == "ok" for row in got[:kept])
    assert got[-1]["error"].startswith(f"the bag is damaged after {kept} messages")
    assert "inside chunk 1: it was cut short" in got[-1]["error"]
