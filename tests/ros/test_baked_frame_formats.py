"""Bags and DDS feed a baked model frames in its own pixel format, run through the commands.

Models baked for bgr, rgb and nv12 read bags written by rosbags (raw Image messages in
bgr8, rgb8 and mono8, and CompressedImage) with siwnet-infer and siwnet-stream, and JPEGs
published over DDS by a peer process with siwnet-stream; their friction is compared with
the plain model's on the same messages (tolerances as in tests/export/test_baked_pixel_formats.py,
from docs/deployment.md).

No `from __future__ import annotations` needed here; cyclonedds runs in the peer only.
"""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("onnx")  # siwnet bake needs the [bake] extra

pytestmark = pytest.mark.slow  # bags and DDS end to end, once per pixel format

REPO = Path(__file__).resolve().parents[2]
CAMERA = REPO / "examples" / "camera.yaml"
MODEL = REPO / "models" / "siwnet-demo.onnx"
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))
BIN = Path(sys.executable).parent
PEER = REPO / "benchmarks" / "dds_peer.py"
DDS_CONFIG = Path(__file__).parent / "cyclonedds-loopback.xml"
FORMATS = ("bgr", "rgb", "nv12")
AGREE = {"bgr": 1e-5, "rgb": 1e-5, "nv12": 0.01}  # docs/deployment.md
ENCODINGS = ("bgr8", "rgb8", "mono8")


def run(*command, timeout: float = 300, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(c) for c in command], check=False, capture_output=True, text=True, timeout=timeout, env=env
    )


def assert_agree(friction: dict, reference: dict, pixel_format: str) -> None:
    assert friction and friction.keys() == reference.keys()
    for name, value in friction.items():
        assert abs(value - reference[name]) <= AGREE[pixel_format], (pixel_format, name, value, reference[name])


@pytest.fixture(scope="module")
def baked(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("baked")
    models = {}
    for pixel_format in FORMATS:
        models[pixel_format] = folder / f"{pixel_format}.onnx"
        done = run(
            BIN / "siwnet", "bake", MODEL, "--calib", CAMERA, "--input", pixel_format, "-o", models[pixel_format]
        )
        assert done.returncode == 0, done.stderr
    return models


@pytest.fixture(scope="module")
def bags(tmp_path_factory, bag_tools) -> tuple[Path, Path]:
    """A bag of raw Image messages (two example frames in each of bgr8, rgb8, mono8) and a bag
    of CompressedImage messages (two example JPEGs)."""
    folder = tmp_path_factory.mktemp("bags")
    start = bag_tools.START_NS
    raw = [
        bag_tools.raw("/camera/image", start + i * 100_000_000, cv2.imread(str(FRAMES[i])), ENCODINGS[i // 2])
        for i in range(6)
    ]
    compressed = [
        bag_tools.compressed("/camera/image/compressed", start + i * 100_000_000, FRAMES[i].read_bytes())
        for i in (6, 7)
    ]
    return (
        bag_tools.write_bag(folder / "raw", "ros2-mcap", raw),
        bag_tools.write_bag(folder / "compressed", "ros1", compressed),
    )


def infer_friction(inputs, model: Path, out: Path, *extra) -> dict[str, float]:
    done = run(BIN / "siwnet-infer", *inputs, "--model", model, *extra, "-o", out)
    assert done.returncode == 0, done.stderr
    with open(out, newline="") as file:
        rows = list(csv.DictReader(file))
    assert all(row["status"] == "ok" for row in rows), rows
    return {row["image"]: float(row["friction"]) for row in rows}


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_bags_through_siwnet_infer(baked, bags, tmp_path, pixel_format):
    friction = infer_friction(bags, baked[pixel_format], tmp_path / "baked.csv")
    reference = infer_friction(bags, MODEL, tmp_path / "plain.csv", "--calib", CAMERA, "--decode", "full")
    assert len(friction) == 8
    assert_agree(friction, reference, pixel_format)


def stream_friction(bag: Path, model: Path, out: Path, *extra) -> dict[int, float]:
    done = run(
        BIN / "siwnet-stream",
        bag,
        "--model",
        model,
        *extra,
        "--every-frame",
        "--max-frame-age",
        "600000",
        "-o",
        out,
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert all(r["status"] == "ok" for r in records), records
    return {r["frame"]: r["friction"] for r in records}


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_bags_through_siwnet_stream(baked, bags, tmp_path, pixel_format):
    for bag, count in zip(bags, (6, 2)):
        friction = stream_friction(bag, baked[pixel_format], tmp_path / f"baked-{bag.stem}.jsonl")
        reference = stream_friction(bag, MODEL, tmp_path / f"plain-{bag.stem}.jsonl", "--calib", CAMERA)
        assert len(friction) == count
        assert_agree(friction, reference, pixel_format)


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_dds_through_siwnet_stream(baked, tmp_path, pixel_format):
    pytest.importorskip("cyclonedds")
    env = {**os.environ, "CYCLONEDDS_URI": DDS_CONFIG.as_uri(), "ROS_DOMAIN_ID": "0"}
    jpegs = tmp_path / "frames.npz"
    np.savez(jpegs, *[np.frombuffer(path.read_bytes(), np.uint8) for path in FRAMES])
    peer = subprocess.Popen(
        [sys.executable, str(PEER), str(jpegs), "--rate", "4", "--count", "12", "--wait", "3", "--listen", "4"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        done = run(
            BIN / "siwnet-stream",
            "ros2:/camera/image/compressed",
            "--ros2",
            "/road/friction",
            "--model",
            baked[pixel_format],
            "--threads",
            "1",
            "-o",
            tmp_path / "r.jsonl",
            "--duration",
            "12",
            "-q",
            env=env,
            timeout=120,
        )
        out, err = peer.communicate(timeout=60)
    finally:
        peer.kill()
    assert done.returncode == 0, done.stderr
    assert peer.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    published = lines[-1]["published"]  # the stamps in the order the peer sent them: JPEG index % 8
    estimated = [m for m in lines[:-1] if m["status"] in (0, 1)]
    assert len(estimated) >= 3
    friction = {m["stamp"]: m["friction"] for m in estimated}
    plain = infer_friction(FRAMES, MODEL, tmp_path / "plain.csv", "--calib", CAMERA, "--decode", "full")
    reference = {stamp: plain[str(FRAMES[published.index(stamp) % len(FRAMES)])] for stamp in friction}
    assert_agree(friction, reference, pixel_format)
