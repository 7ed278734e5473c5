"""Recorded drives as inputs: the image messages of a ROS 1 or ROS 2 bag, in bag order.

    bag = open_bag("drive.bag", topic=None)     # the only image topic, or BagError
    for name, frame in bag.feed(bag.items): ... # frame.data: the message, read as it is taken

rosbags reads ROS 1 `.bag` files, ROS 2 bag folders (a metadata.yaml with sqlite3 `.db3`
or MCAP storage) and bare `.mcap` and `.db3` files, without a ROS install. A bag is read
twice: once when it is opened, for each image message's name (the bag, the topic and the
header stamp in nanoseconds) so that a run knows its inputs (the progress bar, --resume's
order), and once as the frames are taken, so that only the frames in flight are held in
memory. A bag damaged half-way gives the frames before the damage and one error for the
rest; a message that cannot be deserialized gives its own error. An MCAP file cut short is
read by McapScan (ros/mcap_messages.py, over ros/mcap_scan.py), which checks each chunk's
CRC: a damaged chunk's messages are error rows, the other chunks' frames are kept.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from siwnet.calibration.calibration import FrameError
from siwnet.ros.image_messages import IMAGE_TYPES, frame_data, frame_id, stamp_ns
from siwnet.ros.mcap_messages import DamagedBytes, McapScan, describe_error
from siwnet.runtime import frames

BAG_SUFFIXES = (".bag", ".mcap", ".db3")
# A serialized message larger than a frame file may be (plus room for a raw frame's pixels) is refused unread.
MAX_MESSAGE_BYTES = frames.MAX_FILE_BYTES


class BagError(Exception):
    """A bag cannot be used at all (unreadable, no image topic, an unknown or ambiguous topic)."""

    def __init__(self, message: str, image_topics: tuple[str, ...] = ()):
        super().__init__(message)
        self.image_topics = image_topics  # set when a topic must be chosen among these


def is_bag(path: str | Path) -> bool:
    """Whether a path names a bag: a .bag, .mcap or .db3 file, or a ROS 2 bag folder (with metadata.yaml)."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix.lower() in BAG_SUFFIXES


@dataclass
class BagFrame:
    """One image message of a bag: where it is, its stamp, and (once taken) its serialized bytes."""

    bag: Path
    topic: str
    msgtype: str
    index: int  # position among the topic's messages in bag order
    stamp_ns: int
    frame_id: str = ""
    data: bytes | None = None
    error: str | None = None  # why this message (or the bag from here on) gives no frame

    def __fspath__(self) -> str:
        return str(self.bag)


def _reader(path: Path, scan: bool = False):
    """rosbags' reader of any bag; with scan, the sequential reader of a damaged MCAP file."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if scan:
        return McapScan(_mcap_file(path), MAX_MESSAGE_BYTES + 4096)
    # Bags that carry no message definitions (older sqlite3 bags) are read with ROS 2 Humble's types.
    return AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def _mcap_file(path: Path) -> Path | None:
    """The MCAP storage file of a bare .mcap or of a ROS 2 bag folder with one; None otherwise."""
    if path.is_file():
        return path if path.suffix.lower() == ".mcap" else None
    files = sorted(path.glob("*.mcap")) if path.is_dir() else []
    return files[0] if len(files) == 1 else None


def read_header(raw: bytes, cdr: bool) -> tuple[int, str] | None:
    """(stamp in ns, frame_id) of a serialized message that begins with a std_msgs Header, as both
    image types do; None when the bytes do not hold one. Reading it costs far less than
    deserializing the whole message, which the listing of a long bag would otherwise do twice.

    CDR (ROS 2): a 4-byte encapsulation header (its second byte 1 for little-endian), then
    int32 sec, uint32 nanosec, and frame_id as a uint32 length with its NUL and the text.
    ROS 1: uint32 seq, uint32 sec, uint32 nsec, and frame_id as a uint32 length and the text.
    """
    try:
        if cdr:
            if len(raw) < 16 or raw[0] != 0 or raw[1] not in (0, 1):
                return None
            order = "<" if raw[1] == 1 else ">"
            sec, nanosec, length = struct.unpack_from(order + "iII", raw, 4)
            text = raw[16 : 16 + length]
            if length < 1 or len(text) != length or text[-1] != 0:
                return None
            text = text[:-1]
        else:
            _, sec, nanosec, length = struct.unpack_from("<IIII", raw, 0)
            text = raw[16 : 16 + length]
            if len(text) != length:
                return None
        if nanosec >= 1_000_000_000:
            return None
        return sec * 1_000_000_000 + nanosec, text.decode("utf-8")
    except (struct.error, UnicodeDecodeError):
        return None


def _unreadable(path: Path, error: BaseException) -> str:
    advice = ""
    if path.suffix.lower() == ".bag" and "index" in str(error).lower():
        advice = "; `rosbag reindex` repairs a ROS 1 bag whose recording was cut short"
    return f"cannot read the bag: {describe_error(error)}{advice}"


def describe_topics(connections) -> str:
    return ", ".join(f"{c.topic} ({c.msgtype})" for c in connections) or "none"


class BagInput:
    """The image messages of one topic of one bag, named and in bag order (see the module docstring)."""

    def __init__(self, path: str | Path, topic: str | None = None):
        self.path = Path(path)
        self.items: list[tuple[str, BagFrame]] = []
        self.damage: str | None = None  # why the first reading stopped before the end
        self._deserialize = None
        self._is2 = True
        # A damaged MCAP file (a recorder that was killed) is read as far as it goes.
        self._scan = False
        try:
            _reader(self.path).__enter__().close()
        except Exception as error:
            self._scan = _mcap_file(self.path) is not None
            if not self._scan:  # one error row for the bag: the other inputs of the run go on
                self.topic, self.msgtype = topic or "", ""
                self.items = [
                    (str(self.path), BagFrame(self.path, self.topic, "", 0, 0, error=_unreadable(self.path, error)))
                ]
                return
        try:
            with _reader(self.path, self._scan) as reader:
                try:
                    self.topic, self.msgtype = self._choose_topic(reader.connections, topic)
                except BagError as error:
                    if getattr(reader, "damage", None):  # a file cut before any channel of the topic was written
                        raise BagError(f"{error}; the file is damaged: {reader.damage}", error.image_topics) from None
                    raise
                # The reader forgets its types when it closes: the frames are deserialized with these.
                typestore = reader.typestore
                self._deserialize = typestore.deserialize_cdr if reader.is2 else typestore.deserialize_ros1
                self._is2 = reader.is2
                self._list(reader)
            if self.damage is not None and not self._scan and _mcap_file(self.path) is not None:
                # rosbags stops the whole file at a chunk that fails its CRC check; the scan keeps the other chunks.
                self._scan, self.items, self.damage = True, [], None
                with _reader(self.path, scan=True) as reader:
                    self._list(reader)
        except BagError:
            raise
        except Exception as error:  # rosbags' own errors, and OSError, for a bag that cannot be opened
            raise BagError(f"cannot read the bag {self.path}: {describe_error(error)}") from None

    def _choose_topic(self, connections, topic: str | None) -> tuple[str, str]:
        images = sorted({c.topic for c in connections if c.msgtype in IMAGE_TYPES})
        if topic is None:
            if not images:
                raise BagError(
                    f"no image topics in the bag {self.path} (its topics: {describe_topics(connections)}; "
                    f"images are {' or '.join(IMAGE_TYPES)})"
                )
            if len(images) > 1:
                raise BagError(
                    f"the bag {self.path} has {len(images)} image topics: {', '.join(images)}; choose one",
                    tuple(images),
                )
            topic = images[0]
        chosen = [c for c in connections if c.topic == topic]
        if not chosen:
            raise BagError(
                f"no topic {topic} in the bag {self.path} (its topics: {describe_topics(connections)})", tuple(images)
            )
        types = {c.msgtype for c in chosen}
        if not types <= set(IMAGE_TYPES):
            raise BagError(
                f"the topic {topic} in the bag {self.path} carries {', '.join(sorted(types))}, not images "
                f"({' or '.join(IMAGE_TYPES)}); image topics: {', '.join(images) or 'none'}",
                tuple(images),
            )
        if len(types) > 1:
            raise BagError(f"the topic {topic} in the bag {self.path} carries two types: {', '.join(sorted(types))}")
        return topic, types.pop()

    def _connections(self, reader):
        return [c for c in reader.connections if c.topic == self.topic]

    def _list(self, reader) -> None:
        seen: dict[str, int] = {}
        index = 0
        try:
            for connection, log_ns, raw in reader.messages(connections=self._connections(reader)):
                if connection is None:  # a chunk of a damaged MCAP file whose messages cannot be listed
                    self.items.append(
                        (
                            f"{self.path}:{self.topic}@lost{log_ns}",
                            BagFrame(
                                self.path,
                                self.topic,
                                self.msgtype,
                                index,
                                log_ns,
                                error=f"messages from {log_ns} ns on are lost: {raw.reason}",
                            ),
                        )
                    )
                    continue  # not a message: feed() does not count it
                frame = BagFrame(self.path, self.topic, connection.msgtype, index, log_ns)
                try:
                    if len(raw) > MAX_MESSAGE_BYTES:
                        raise FrameError(
                            f"message of {len(raw)} bytes, more than the {MAX_MESSAGE_BYTES} a frame may have"
                        )
                    header = read_header(raw, self._is2)
                    if isinstance(raw, DamagedBytes):  # its stamp names the row; the frame is never used
                        frame.stamp_ns, frame.frame_id = header or (log_ns, "")
                        raise FrameError(raw.damage)
                    if header is None:  # not a header as the image types begin: let the deserializer say why
                        message = self._deserialize(raw, connection.msgtype)
                        header = stamp_ns(message), frame_id(message)
                    frame.stamp_ns, frame.frame_id = header
                except FrameError as error:
                    frame.error = str(error)
                except Exception as error:
                    frame.error = f"the {connection.msgtype} message cannot be deserialized ({describe_error(error)})"
                name = f"{self.path}:{self.topic}@{frame.stamp_ns}"
                seen[name] = seen.get(name, 0) + 1
                if seen[name] > 1:  # two messages with one stamp: each keeps a name of its own
                    name = f"{name}#{seen[name]}"
                self.items.append((name, frame))
                index += 1
        except Exception as error:  # a truncated or corrupt bag: what was read before stays
            self.damage = (
                f"the bag is damaged after {index} messages of {self.topic} ({describe_error(error)}); "
                "the frames before the damage were read"
            )
            self.items.append(
                (
                    f"{self.path}:{self.topic}@damaged",
                    BagFrame(self.path, self.topic, self.msgtype, index, 0, error=self.damage),
                )
            )

    def feed(self, todo: Iterable[tuple[str, BagFrame]]) -> Iterator[tuple[str, BagFrame]]:
        """The todo items (some of `items`, in their order) with their messages' bytes, read as they are taken."""
        failure: str | None = None
        position, raw = -1, None
        reader = _reader(self.path, self._scan)
        try:
            reader.open()
            messages = reader.messages(connections=self._connections(reader))
        except Exception as error:
            failure = f"the bag could not be read again ({describe_error(error)})"
        try:
            for name, frame in todo:
                if frame.error is None and failure is None:
                    try:
                        while position < frame.index:
                            connection, _, raw = next(messages)
                            position += connection is not None  # a lost chunk is not a message
                    except StopIteration:
                        failure = "the bag ended before this message when it was read again"
                    except Exception as error:
                        failure = f"the bag could not be read to the end again ({describe_error(error)})"
                if frame.error is not None:
                    yield name, frame
                elif failure is not None:
                    yield name, replace(frame, error=failure)
                else:
                    yield name, replace(frame, data=raw)
        finally:
            if reader.stack is not None:
                reader.close()

    def reader_of_frames(
        self, max_pixels: int = frames.DEFAULT_MAX_PIXELS, expected_size: tuple[int, int] | None = None
    ):
        """read(frame) -> the frame's file bytes or BGR array, FrameError with the reason (for the pipeline)."""
        deserialize = self._deserialize

        def read(frame: BagFrame) -> bytes | np.ndarray:
            if frame.error is not None:
                raise FrameError(frame.error)
            try:
                message = deserialize(frame.data, frame.msgtype)
            except Exception as error:
                raise FrameError(
                    f"the {frame.msgtype} message cannot be deserialized ({describe_error(error)})"
                ) from None
            return frame_data(message, frame.msgtype, max_pixels, expected_size)

        return read


class BagFrames:
    """The image messages of one or more bags as a run's inputs: items, feed and read for the folder run."""

    def __init__(
        self,
        bags: list[BagInput],
        max_pixels: int = frames.DEFAULT_MAX_PIXELS,
        expected_size: tuple[int, int] | None = None,
    ):
        self.bags = bags
        self.items = [item for bag in bags for item in bag.items]
        self._reads = {(bag.path, bag.topic): bag.reader_of_frames(max_pixels, expected_size) for bag in bags}

    def feed(self, todo: list[tuple[str, BagFrame]]) -> Iterator[tuple[str, BagFrame]]:
        for bag in self.bags:
            yield from bag.feed([item for item in todo if (item[1].bag, item[1].topic) == (bag.path, bag.topic)])

    def read(self, frame: BagFrame) -> bytes | np.ndarray:
        return self._reads[frame.bag, frame.topic](frame)

    def stamps(self) -> dict[str, tuple[int, str]]:
        """name -> (header stamp in ns, frame_id) of every item."""
        return {name: (frame.stamp_ns, frame.frame_id) for name, frame in self.items}
