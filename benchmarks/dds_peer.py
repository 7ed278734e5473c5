"""The other side of siwnet-stream over DDS, a process of its own (tests/ros/test_dds.py and
benchmarks/ros_bench.py): a camera publishing CompressedImage at a rate, and a planner
subscribed to RoadFriction, declared here from the ROS 2 wire conventions alone (it imports
nothing of siwnet). It prints one JSON line per RoadFriction received, then a summary. With
--tracks it also subscribes to RoadFrictionTracks on /road/friction/tracks and prints a line
per message received there too ("kind": "tracks").

    python benchmarks/dds_peer.py FRAMES.npz --rate 10 --count 20 --listen 4
"""

import argparse
import json
import sys
import time
from dataclasses import dataclass

import numpy as np
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float32, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header
    format: str
    data: sequence[uint8]


def _data_as_bytes(kind) -> None:
    """Carry `data` (uint8[] on the wire, sequence<uint8>) as one bytes object.

    cyclonedds maps a sequence of uint8 to a Python list of ints, which costs hundreds of
    milliseconds for a camera frame each way; its bytes machine writes and reads the same
    wire format (a uint32 length, then the octets) in a copy. The declared type, which
    discovery compares, stays sequence<uint8>.
    """
    from cyclonedds.idl._machinery import BytesMachine

    kind.__idl__.populate()
    for machine in (kind.__idl__.v1_machine, kind.__idl__.v2_machine):
        if machine is not None:
            machine.members_machines["data"] = BytesMachine()


_data_as_bytes(CompressedImage)


@dataclass
class RoadFriction(IdlStruct, typename="siwnet_msgs::msg::dds_::RoadFriction_"):
    header: Header
    friction: float32
    sigma: float32
    lower: float32
    upper: float32
    grip: float32
    interval_level: float32
    status: uint8
    reason: str


@dataclass
class RoadFrictionTracks(IdlStruct, typename="siwnet_msgs::msg::dds_::RoadFrictionTracks_"):
    header: Header
    track: sequence[str]
    friction: sequence[float32]
    sigma: sequence[float32]
    lower: sequence[float32]
    upper: sequence[float32]
    interval_level: float32
    status: uint8
    reason: str


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("frames", help="an .npz of JPEG byte arrays, published in turn")
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--count", type=int, default=20)
    parser.add_argument("--wait", type=float, default=2.0, help="seconds for discovery before publishing")
    parser.add_argument("--listen", type=float, default=3.0, help="seconds to keep listening after the last frame")
    parser.add_argument("--tracks", action="store_true", help="also listen to RoadFrictionTracks")
    args = parser.parse_args()
    jpegs = [bytes(array) for array in np.load(args.frames).values()]
    participant = DomainParticipant(0)
    camera = DataWriter(
        participant,
        Topic(participant, "rt/camera/image/compressed", CompressedImage),
        qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5)),
    )
    planner = DataReader(
        participant,
        Topic(participant, "rt/road/friction", RoadFriction),
        qos=Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10)),
    )
    reliable = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10))
    tracks = (
        DataReader(participant, Topic(participant, "rt/road/friction/tracks", RoadFrictionTracks), qos=reliable)
        if args.tracks
        else None
    )
    published: dict[int, int] = {}
    received = []
    received_tracks = []

    def listen() -> None:
        for message in planner.take(N=100):
            if not hasattr(message, "header"):  # an InvalidSample: the writer went away
                continue
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            received.append(stamp)
            print(
                json.dumps(
                    {
                        "stamp": stamp,
                        "arrived_ns": time.time_ns(),
                        "published_ns": published.get(stamp),
                        "status": message.status,
                        "friction": message.friction,
                        "lower": message.lower,
                        "upper": message.upper,
                        "frame_id": message.header.frame_id,
                        "reason": message.reason,
                    }
                ),
                flush=True,
            )
        for message in tracks.take(N=100) if tracks is not None else ():
            if not hasattr(message, "header"):
                continue
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            received_tracks.append(stamp)
            print(
                json.dumps(
                    {
                        "kind": "tracks",
                        "stamp": stamp,
                        "status": message.status,
                        "track": list(message.track),
                        "friction": list(message.friction),
                        "sigma": list(message.sigma),
                        "lower": list(message.lower),
                        "upper": list(message.upper),
                        "frame_id": message.header.frame_id,
                        "reason": message.reason,
                    }
                ),
                flush=True,
            )

    time.sleep(args.wait)
    period = 1.0 / args.rate
    next_at = time.monotonic()
    for index in range(args.count):
        while time.monotonic() < next_at:
            listen()
            time.sleep(0.001)
        stamp = time.time_ns()
        published[stamp] = stamp
        camera.write(
            CompressedImage(
                Header(Time(stamp // 1_000_000_000, stamp % 1_000_000_000), "peer_camera"),
                "jpeg",
                jpegs[index % len(jpegs)],
            )
        )
        next_at += period
    end = time.monotonic() + args.listen
    while time.monotonic() < end:
        listen()
        time.sleep(0.001)
    summary = {"published": sorted(published), "received": len(received)}
    if tracks is not None:
        summary["received_tracks"] = len(received_tracks)
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    sys.exit(main())
