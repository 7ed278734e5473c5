"""Bags and DDS: what reading a bag costs siwnet-infer, and the latency of siwnet-stream over DDS.

    python benchmarks/ros_bench.py [--frames 120] [--repeats 3] [--dds-count 150]

(a) The same 1920x1024 JPEG frames of the bundled camera as a folder, as a ROS 2 bag (MCAP
    storage) and as a ROS 1 bag, each run through `siwnet-infer --int8` in its own process,
    taken in turn, --repeats times: the wall time of the whole command (the bag's listing
    included) and the frames/s of its summary, medians; what the summary's rate leaves out of
    the wall time is the start-up (imports, the model's loading) and a bag's listing. Goal: a
    bag's frame rate at most 5% below the folder's. The rows must agree within 1e-6.
(b) A Cyclone DDS peer (benchmarks/dds_peer.py, its own process) publishes the frames as
    CompressedImage at 10 Hz on 127.0.0.1 (tests/ros/cyclonedds-loopback.xml) and subscribes
    to RoadFriction; `siwnet-stream ros2:/camera/image/compressed --ros2 /road/friction --int8`
    runs between them. From each image's publication to its RoadFriction's arrival (one clock:
    one host), from 2 s after the first image on, against the work's own median (decode + warp + inference, the records'
    latency_ms). Goal: p99 at most that median + 10 ms. Needs the [ros] extra.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "tests" / "ros" / "cyclonedds-loopback.xml"
TOPIC = "/camera/image/compressed"


def make_jpegs(count: int) -> list[bytes]:
    """Smooth colour texture with sensor noise, 1920x1024: about as costly to decode as a road frame."""
    rng = np.random.default_rng(0)
    jpegs = []
    for _ in range(count):
        coarse = rng.integers(0, 256, (1024 // 16, 1920 // 16, 3), dtype=np.uint8)
        image = cv2.resize(coarse, (1920, 1024), interpolation=cv2.INTER_CUBIC)
        image = np.clip(image + rng.normal(0, 6, image.shape), 0, 255).astype(np.uint8)
        jpegs.append(cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
    return jpegs


def write_inputs(folder: Path, jpegs: list[bytes]) -> dict[str, Path]:
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    frames = folder / "frames"
    frames.mkdir()
    for index, jpeg in enumerate(jpegs):
        (frames / f"frame_{index:04d}.jpg").write_bytes(jpeg)
    inputs = {"folder": frames}
    for kind, path in (("ros2 bag (MCAP)", folder / "drive_mcap"), ("ros1 bag", folder / "drive.bag")):
        ros1 = kind == "ros1 bag"
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        types = store.types
        writer = Writer1(path) if ros1 else Writer2(path, version=8, storage_plugin=StoragePlugin.MCAP)
        with writer:
            connection = writer.add_connection(TOPIC, "sensor_msgs/msg/CompressedImage", typestore=store)
            for index, jpeg in enumerate(jpegs):
                stamp_ns = 1_700_000_000_000_000_000 + index * 100_000_000
                header = dict(
                    stamp=types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                    frame_id="front_camera",
                )
                if ros1:
                    header["seq"] = index
                message = types["sensor_msgs/msg/CompressedImage"](
                    header=types["std_msgs/msg/Header"](**header), format="jpeg", data=np.frombuffer(jpeg, np.uint8)
                )
                data = (
                    store.serialize_ros1(message, message.__msgtype__)
                    if ros1
                    else store.serialize_cdr(message, message.__msgtype__)
                )
                writer.write(connection, stamp_ns, data)
        inputs[kind] = path
    return inputs


def infer_run(path: Path, out: Path) -> tuple[float, float]:
    """(wall seconds of the whole command, frames/s of its summary)."""
    command = [str(Path(sys.executable).parent / "siwnet-infer"), str(path), "--int8", "-o", str(out), "--no-progress"]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed: {done.stderr.strip()}")
    rate = float(re.search(r"([\d.]+) frames/s", done.stderr).group(1))
    return wall, rate


def numbers(path: Path) -> list[list[float]]:
    with open(path, newline="") as file:
        return [
            [float(row[n]) for n in ("friction", "sigma", "lower", "upper", "grip")] for row in csv.DictReader(file)
        ]


def bag_cost(folder: Path, jpegs: list[bytes], repeats: int) -> None:
    inputs = write_inputs(folder, jpegs)
    walls = {kind: [] for kind in inputs}
    rates = {kind: [] for kind in inputs}
    for _ in range(repeats):
        for kind, path in inputs.items():
            wall, rate = infer_run(path, folder / f"{kind.split()[0]}.csv")
            walls[kind].append(wall)
            rates[kind].append(rate)
    reference = numbers(folder / "folder.csv")
    print(f"\n(a) siwnet-infer --int8 on {len(jpegs)} 1920x1024 frames, medians of {repeats} runs taken in turn\n")
    print("| input | frames/s (summary) | vs folder | whole command s | start-up and listing s | rows vs folder |")
    print("| --- | ---: | ---: | ---: | ---: | --- |")
    base = statistics.median(rates["folder"])
    for kind in inputs:
        got = numbers(folder / f"{kind.split()[0]}.csv")
        agree = len(got) == len(reference) and float(np.max(np.abs(np.subtract(got, reference)))) <= 1e-6
        rate, wall = statistics.median(rates[kind]), statistics.median(walls[kind])
        # What the summary's rate does not cover: imports, the model's loading and a bag's listing.
        fixed = statistics.median(w - len(jpegs) / r for w, r in zip(walls[kind], rates[kind]))
        print(
            f"| {kind} | {rate:.2f} | {rate / base:.3f}x | {wall:.2f} | {fixed:.2f} | "
            f"{'equal within 1e-6' if agree else 'DIFFERENT'} |"
        )


def dds_latency(folder: Path, jpegs: list[bytes], count: int) -> None:
    frames = folder / "frames.npz"
    np.savez(frames, *[np.frombuffer(jpeg, np.uint8) for jpeg in jpegs[:10]])
    env = {**os.environ, "CYCLONEDDS_URI": CONFIG.as_uri(), "ROS_DOMAIN_ID": "0"}
    records = folder / "records.jsonl"
    publish_s = count / 10.0
    peer = subprocess.Popen(
        [
            sys.executable,
            str(REPO / "benchmarks" / "dds_peer.py"),
            str(frames),
            "--rate",
            "10",
            "--count",
            str(count),
            "--wait",
            "3",
            "--listen",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    stream = subprocess.run(
        [
            str(Path(sys.executable).parent / "siwnet-stream"),
            f"ros2:{TOPIC}",
            "--ros2",
            "/road/friction",
            "--int8",
            "-o",
            str(records),
            "--duration",
            str(publish_s + 5),
            "-q",
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    out, err = peer.communicate(timeout=publish_s + 60)
    if stream.returncode != 0 or peer.returncode != 0:
        raise SystemExit(f"the DDS run failed: {stream.stderr.strip()} {err.strip()}")
    received = [json.loads(line) for line in out.splitlines()[:-1]]
    first = min(json.loads(out.splitlines()[-1])["published"])
    # The steady part: from 2 s after the first image (the first frames warm the session up).
    steady = [
        m
        for m in received
        if m["status"] in (0, 1) and m["published_ns"] and m["published_ns"] >= first + 2_000_000_000
    ]
    latency = [(m["arrived_ns"] - m["published_ns"]) / 1e6 for m in steady]
    rows = [r for r in map(json.loads, records.read_text().splitlines()) if r["status"] in ("ok", "late")]
    work = [r["latency_ms"] for r in rows]
    # age_ms runs from the image's stamp (its publication) to the end of the work: less the work,
    # the way in (transport, deserialisation, the hand-over to the model loop).
    way_in = [r["age_ms"] - r["latency_ms"] for r in rows]
    p50, p99 = np.percentile(latency, 50), np.percentile(latency, 99)
    median_work = statistics.median(work)
    print(f"\n(b) siwnet-stream over DDS, {count} 1920x1024 CompressedImage frames at 10 Hz on loopback\n")
    print("| figure | value |")
    print("| --- | ---: |")
    print(
        f"| RoadFriction messages received / images published | {len(received)} / {count} "
        f"({len(latency)} in the steady part) |"
    )
    print(f"| publication to arrival p50 / p99 / max ms | {p50:.1f} / {p99:.1f} / {max(latency):.1f} |")
    print(
        f"| the work's own (decode + checks + warp + inference) median / p99 ms | {median_work:.1f} / "
        f"{np.percentile(work, 99):.1f} |"
    )
    print(
        f"| publication to the start of the work (age less work) median / p99 ms | "
        f"{statistics.median(way_in):.1f} / {np.percentile(way_in, 99):.1f} |"
    )
    verdict = "met" if p99 <= median_work + 10 else "missed"
    print(f"| goal p99 <= median work + 10 ms | {verdict} ({p99 - median_work:+.1f} ms over the work) |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dds-count", type=int, default=150, help="frames published at 10 Hz (0: skip (b))")
    parser.add_argument("--skip-bags", action="store_true")
    args = parser.parse_args()
    jpegs = make_jpegs(args.frames)
    with tempfile.TemporaryDirectory(prefix="siwnet-ros-bench-") as folder:
        if not args.skip_bags:
            bag_cost(Path(folder), jpegs, args.repeats)
        if args.dds_count:
            dds_latency(Path(folder), jpegs, args.dds_count)


if __name__ == "__main__":
    main()
