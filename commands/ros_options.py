"""The ROS options that siwnet-infer and siwnet-stream share: bags in, MCAP out (docs/ros.md).

Each use checks for the [ros] extra first, so that a command given a bag, an .mcap output
or a DDS topic without it says so in one line instead of failing on an import.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from siwnet.commands.options import UsageError
from siwnet.ros import road_friction
from siwnet.ros.bags import BagError, BagInput, is_bag
from siwnet.ros.extra import RosExtraError, require


def add_topics(parser: argparse.ArgumentParser, *, with_images: bool = True) -> argparse._ArgumentGroup:
    group = parser.add_argument_group("ROS bags and MCAP (docs/ros.md; the [ros] extra)")
    group.add_argument("--topic", metavar="TOPIC", help="the image topic of a bag (default: its only image topic)")
    group.add_argument(
        "--out-topic",
        default=road_friction.DEFAULT_TOPIC,
        metavar="TOPIC",
        help=f"the RoadFriction topic of an .mcap output (default {road_friction.DEFAULT_TOPIC}); "
        "RoadFrictionTracks go on it + /tracks when the model and camera file have wheel tracks",
    )
    if not with_images:
        group.add_argument(
            "--ros2",
            metavar="TOPIC",
            help="also publish each record as siwnet_msgs/msg/RoadFriction on this ROS 2 topic over "
            "DDS (ROS_DOMAIN_ID, CYCLONEDDS_URI), and RoadFrictionTracks on it + /tracks in a run with wheel tracks",
        )
        return group
    group.add_argument(
        "--with-images",
        action="store_true",
        help="also write the annotated frame (ROI, BEV, gauge) to an .mcap output, as "
        "sensor_msgs/msg/CompressedImage on the RoadFriction topic + /annotated",
    )
    return group


def is_mcap_output(output: Path | None, fmt: str | None) -> bool:
    return fmt == "mcap" or (fmt is None and output is not None and output.suffix.lower() == ".mcap")


def require_extra(use: str, what: str) -> None:
    try:
        require(use, what)
    except RosExtraError as error:
        raise UsageError(str(error)) from None


def bag_paths(paths: list[str]) -> list[str]:
    """The paths that name bags, each once; UsageError when bags and image files are mixed."""
    bags = list(dict.fromkeys(path for path in paths if is_bag(path)))
    if bags and len(bags) != len(dict.fromkeys(paths)):
        raise UsageError("give bags and image files or folders in separate runs")
    return bags


def open_bags(paths: list[str], topic: str | None) -> list[BagInput]:
    require_extra("bags", "reading a bag")
    bags = []
    for path in paths:
        try:
            bag = BagInput(path, topic)
        except BagError as error:
            hint = " with --topic TOPIC" if error.image_topics and topic is None else ""
            raise UsageError(f"{error}{hint}") from None
        if not bag.items:
            raise UsageError(f"no messages on {bag.topic} in the bag {path}")
        bags.append(bag)
    return bags


def image_topic(out_topic: str) -> str:
    return out_topic.rstrip("/") + "/annotated"


def check_out_topic(topic: str) -> None:
    if not topic.startswith("/") or any(not (c.isalnum() or c in "_/~") for c in topic) or "//" in topic:
        raise UsageError(f"--out-topic {topic!r}: a ROS topic name such as /road/friction (letters, digits, _ and /)")


def open_bag(path: str, topic: str | None) -> BagInput:
    """One bag for siwnet-stream: a bag that cannot be read at all is a usage error here."""
    (bag,) = open_bags([path], topic)
    if len(bag.items) == 1 and bag.items[0][1].error and not bag.msgtype:
        raise UsageError(f"{path}: {bag.items[0][1].error}")
    return bag


def dds_source(topic: str, max_pixels: int, size: tuple[int, int] | None):
    """The source ros2:TOPIC: a CompressedImage (a name ending in /compressed) or Image topic."""
    require_extra("dds", "a ros2: source")
    from siwnet.ros.dds import DdsError, DdsSource

    try:
        return DdsSource(topic, max_pixels=max_pixels, expected_size=size)
    except DdsError as error:
        raise UsageError(f"ros2:{topic}: {error}") from None


def dds_output(topic: str, estimator, source):
    from siwnet.ros.dds import DdsError, DdsOutput

    try:
        tracks = None if estimator.tracks is None else estimator.tracks.names
        return DdsOutput(topic, estimator.contract.interval_level, getattr(source, "stamps", None), tracks=tracks)
    except DdsError as error:
        raise UsageError(f"--ros2 {topic}: {error}") from None
