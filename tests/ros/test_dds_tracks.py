"""siwnet-stream --ros2 with the bundled tracks model: RoadFrictionTracks beside each RoadFriction,
received by a Cyclone DDS peer in another process on the loopback interface (benchmarks/dds_peer.py)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands import stream
from siwnet.models import TRACKS_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.stream.captured_frame import CapturedFrame
from siwnet.stream.loop import estimate_frame

pytest.importorskip("cyclonedds")

HERE = Path(__file__).parent
REPO = HERE.parent.parent
PEER = REPO / "benchmarks" / "dds_peer.py"
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))[:4]


@pytest.mark.slow
def test_a_run_with_tracks_publishes_road_friction_tracks_beside_each_road_friction(tmp_path, monkeypatch):
    monkeypatch.setenv("CYCLONEDDS_URI", (HERE / "cyclonedds-loopback.xml").as_uri())
    monkeypatch.setenv("ROS_DOMAIN_ID", "0")
    jpegs = [path.read_bytes() for path in FRAMES]
    frames = tmp_path / "frames.npz"
    np.savez(frames, *[np.frombuffer(jpeg, np.uint8) for jpeg in jpegs])
    peer = subprocess.Popen(
        [sys.executable, str(PEER), str(frames), "--rate", "4", "--count", "12", "--wait", "2", "--listen", "4"]
        + ["--tracks"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )
    try:
        code = stream.main(
            [
                "ros2:/camera/image/compressed",
                "--ros2",
                "/road/friction",
                "--model",
                str(TRACKS_MODEL),
                "--calib",
                str(DEFAULT_CAMERA),
                "--threads",
                "1",
                "-o",
                str(tmp_path / "r.jsonl"),
                "--duration",
                "8",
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
    summary = lines[-1]
    whole = {m["stamp"]: m for m in lines[:-1] if m.get("kind") != "tracks"}
    tracks = {m["stamp"]: m for m in lines[:-1] if m.get("kind") == "tracks"}
    assert summary["received_tracks"] == len(tracks) == summary["received"] == len(whole) >= 8
    assert tracks.keys() == whole.keys()  # one RoadFrictionTracks per RoadFriction, the same stamp

    # What the same estimator gives for each published frame, whole ROI and per track.
    estimator = FrictionEstimator(TRACKS_MODEL, DEFAULT_CAMERA)
    expected = [estimate_frame(estimator, CapturedFrame(data=jpeg)) for jpeg in jpegs]
    estimated = 0
    for stamp, message in tracks.items():
        assert message["track"] == ["left", "right"] and message["status"] == whole[stamp]["status"]
        if message["status"] not in (0, 1):
            assert all(math.isnan(v) for field in ("friction", "lower", "upper") for v in message[field])
            continue
        estimated += 1
        assert stamp in set(summary["published"]) and message["frame_id"] == "peer_camera"
        # the frame this RoadFriction came from, and that frame's track numbers in its RoadFrictionTracks
        (frame,) = [e for e in expected if abs(e.friction - whole[stamp]["friction"]) < 1e-5]
        for k, name in enumerate(("left", "right")):
            for field in ("friction", "sigma", "lower", "upper"):
                assert message[field][k] == pytest.approx(getattr(frame.tracks[name], field), abs=1e-5)
    assert estimated >= 6
    stale = [m for m in tracks.values() if m["status"] == 3]
    assert stale and all(m["reason"].startswith("no frame for") for m in stale)
