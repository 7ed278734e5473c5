"""siwnet-stream over DDS, with a Cyclone DDS peer in another process on the loopback interface.

No `from __future__ import annotations` here: cyclonedds reads the IdlStruct below at run time.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from siwnet.commands import stream

pytest.importorskip("cyclonedds")

HERE = Path(__file__).parent
CONFIG = HERE / "cyclonedds-loopback.xml"
PEER = HERE.parent.parent / "benchmarks" / "dds_peer.py"  # the benchmark's peer: one camera and planner for both


@pytest.fixture
def loopback_dds(monkeypatch):
    """This process and the peers it starts use DDS on 127.0.0.1 only, in a domain of the test's own."""
    monkeypatch.setenv("CYCLONEDDS_URI", CONFIG.as_uri())
    monkeypatch.setenv("ROS_DOMAIN_ID", "0")
    return dict(os.environ)


@pytest.mark.slow
def test_images_from_a_ros2_topic_come_back_as_road_friction_with_their_stamps(
    tmp_path, loopback_dds, textured_frame, small_camera_path
):
    small_jpegs = [cv2.imencode(".jpg", textured_frame(160 + i, noise=5))[1].tobytes() for i in range(4)]
    frames = tmp_path / "frames.npz"
    np.savez(frames, *[np.frombuffer(jpeg, np.uint8) for jpeg in small_jpegs])
    peer = subprocess.Popen(
        [sys.executable, str(PEER), str(frames), "--rate", "10", "--count", "20", "--wait", "2", "--listen", "5"]
        + ["--tracks"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=loopback_dds,
    )
    try:
        code = stream.main(
            [
                "ros2:/camera/image/compressed",
                "--ros2",
                "/road/friction",
                "--int8",
                "--calib",
                str(small_camera_path),
                "--threads",
                "1",
                "-o",
                str(tmp_path / "r.jsonl"),
                "--duration",
                "9",
                "--stale-after",
                "0.5",
                "-q",
            ]
        )
        out, err = peer.communicate(timeout=30)
    finally:
        peer.kill()
    assert code == 0
    assert peer.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    summary, received = lines[-1], lines[:-1]
    assert summary["received_tracks"] == 0  # a run without tracks publishes no RoadFrictionTracks
    records = [json.loads(line) for line in (tmp_path / "r.jsonl").read_text().splitlines()]
    estimated = [r for r in records if r["status"] in ("ok", "late")]
    # The frames arrived (best effort over loopback), and the newest frame wins when the model is busy.
    assert estimated[-1]["frame"] >= 17 and len(estimated) >= 8
    assert len(estimated) + sum(r["dropped"] for r in estimated) == estimated[-1]["frame"] + 1
    assert any(r["status"] == "stale" for r in records[-3:])  # the peer stopped publishing
    # Every RoadFriction the planner got is stamped with one of the images the camera published.
    with_numbers = [m for m in received if m["status"] in (0, 1)]
    assert len(with_numbers) == len(estimated)
    assert all(m["stamp"] in set(summary["published"]) and m["frame_id"] == "peer_camera" for m in with_numbers)
    assert [m["friction"] for m in with_numbers] == pytest.approx([r["friction"] for r in estimated], abs=1e-6)
    stale = [m for m in received if m["status"] == 3]
    assert stale and all(np.isnan(m["friction"]) and m["reason"].startswith("no frame for") for m in stale)
    latency_ms = [(m["arrived_ns"] - m["published_ns"]) / 1e6 for m in with_numbers]
    assert max(latency_ms) < 2000


def test_frame_data_goes_on_the_wire_as_the_plain_uint8_sequence_would():
    from dataclasses import dataclass

    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import sequence, uint8

    from siwnet.ros import dds_types

    @dataclass
    class PlainCompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
        header: dds_types.Header
        format: str
        data: sequence[uint8]

    data = bytes(range(256)) * 40 + b"\x01\x02\x03"
    header = dds_types.Header(dds_types.Time(1_700_000_000, 5), "front_camera")
    wire = dds_types.CompressedImage(header, "jpeg", data).serialize()
    assert wire == PlainCompressedImage(header, "jpeg", list(data)).serialize()
    back = dds_types.CompressedImage.deserialize(wire)
    assert back.data == data and isinstance(back.data, bytes) and back.header.stamp.nanosec == 5
