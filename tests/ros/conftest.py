"""Bags written by rosbags for the tests: ROS 1 .bag, ROS 2 folders (sqlite3 and MCAP), bare .mcap and .db3."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

COMPRESSED = "sensor_msgs/msg/CompressedImage"
RAW = "sensor_msgs/msg/Image"
BAG_KINDS = ("ros1", "ros2-sqlite3", "ros2-mcap", "mcap-file", "db3-file")
START_NS = 1_700_000_000_123_456_789


@dataclass
class Message:
    """One message to write: a topic, its type and the fields that differ from an image's defaults."""

    topic: str
    msgtype: str
    stamp_ns: int
    fields: dict
    raw: bytes | None = None  # serialized bytes to write as they are (a damaged message)
    log_ns: int | None = None  # when the recorder logged it (default: its stamp)


def compressed(topic: str, stamp_ns: int, image: np.ndarray | bytes, suffix: str = ".jpg", damage=None) -> Message:
    """A CompressedImage of an image (encoded here) or of a file's bytes; damage(bytes) -> bytes spoils them."""
    if isinstance(image, bytes):
        data = image
    else:
        ok, data = cv2.imencode(suffix, image, [cv2.IMWRITE_JPEG_QUALITY, 95] if suffix == ".jpg" else [])
        assert ok
        data = data.tobytes()
    if damage is not None:
        data = damage(data)
    return Message(topic, COMPRESSED, stamp_ns, {"format": suffix[1:].replace("jpg", "jpeg"), "data": data})


def raw(topic: str, stamp_ns: int, image: np.ndarray, encoding: str = "bgr8", pad: int = 0) -> Message:
    """An Image message; pad: bytes added to each row (a step longer than the row)."""
    if encoding == "rgb8":
        pixels = image[:, :, ::-1]
    elif encoding == "mono8":
        pixels = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    elif encoding == "bgra8":
        pixels = cv2.cvtColor(image, cv2.COLOR_BGR2BGRA)
    elif encoding == "rgba8":
        pixels = cv2.cvtColor(image, cv2.COLOR_BGR2RGBA)
    else:
        pixels = image
    height, width = pixels.shape[:2]
    rows = pixels.reshape(height, -1)
    if pad:
        rows = np.concatenate([rows, np.zeros((height, pad), np.uint8)], axis=1)
    return Message(
        topic,
        RAW,
        stamp_ns,
        {
            "height": height,
            "width": width,
            "encoding": encoding,
            "is_bigendian": 0,
            "step": rows.shape[1],
            "data": np.ascontiguousarray(rows).tobytes(),
        },
    )


def _message(store, message: Message, ros1: bool):
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](
        sec=message.stamp_ns // 1_000_000_000, nanosec=message.stamp_ns % 1_000_000_000
    )
    header_fields = {"stamp": stamp, "frame_id": "front_camera"}
    if ros1:
        header_fields["seq"] = 0
    header = types["std_msgs/msg/Header"](**header_fields)
    fields = dict(message.fields)
    fields["data"] = np.frombuffer(fields["data"], np.uint8)
    return types[message.msgtype](header=header, **fields)


def write_bag(path: Path, kind: str, messages: list[Message], extra_topics: dict[str, str] | None = None) -> Path:
    """Write the messages as a bag of `kind` (logged at log_ns or their stamps); its path."""
    ros1 = kind == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    topics = {m.topic: m.msgtype for m in messages} | (extra_topics or {})
    if ros1:
        path = path.with_suffix(".bag")
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.SQLITE3 if kind in ("ros2-sqlite3", "db3-file") else StoragePlugin.MCAP
        folder = path.with_suffix("") if kind.endswith("-file") else path
        writer = Writer2(folder, version=8, storage_plugin=plugin)
    with writer:
        connections = {
            topic: writer.add_connection(topic, msgtype, typestore=store) for topic, msgtype in topics.items()
        }
        for message in messages:
            data = message.raw
            if data is None:
                built = _message(store, message, ros1)
                data = (store.serialize_ros1 if ros1 else store.serialize_cdr)(built, message.msgtype)
            writer.write(connections[message.topic], message.log_ns or message.stamp_ns, bytes(data))
    if kind.endswith("-file"):  # a bare storage file, without the folder's metadata.yaml
        (stored,) = [p for p in folder.iterdir() if p.suffix in (".mcap", ".db3")]
        path = path.with_suffix(stored.suffix)
        shutil.move(stored, path)
        shutil.rmtree(folder)
    return path


@pytest.fixture(scope="session")
def bag_tools():
    """The helpers above, for the tests of this folder."""
    return type(
        "BagTools",
        (),
        {
            "write_bag": staticmethod(write_bag),
            "compressed": staticmethod(compressed),
            "raw": staticmethod(raw),
            "Message": Message,
            "KINDS": BAG_KINDS,
            "START_NS": START_NS,
        },
    )
