"""A killed recorder's MCAP file as a bag: the channels and messages that ros/mcap_scan.py reads
from its start, for BagInput (ros/bags.py) in place of rosbags' reader, which refuses such files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class _Channel:
    id: int
    topic: str
    msgtype: str


class DamagedBytes(bytes):
    """A message's bytes that cannot be trusted (its MCAP chunk fails its CRC check); damage says why."""

    damage: str = ""


@dataclass(frozen=True)
class LostMessages:
    """Messages that cannot be listed (an MCAP chunk that cannot be read); reason says why."""

    reason: str


class McapScan:
    """The messages of an MCAP file read record by record from its start, as far as they go
    (ros/mcap_scan.py: each chunk checked against its CRC, a cut chunk read as far as it goes).

    A recorder that was killed leaves an MCAP file without its index and footer, which
    rosbags refuses to open; the records before the cut are whole and are read here.
    Messages are CDR (ROS 2) with ROS 2 Humble's types. messages() gives, besides
    (channel, log time, bytes), DamagedBytes for a damaged chunk's messages and
    (None, start time, LostMessages) for a chunk whose messages cannot be listed.
    """

    is2 = True

    def __init__(self, path: Path, record_size_limit: int):
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        self.record_size_limit = record_size_limit
        self.typestore = get_typestore(Stores.ROS2_HUMBLE)
        self.connections: list[_Channel] = []
        self.stack = None
        self.damage: str | None = None

    def __enter__(self) -> McapScan:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        from siwnet.ros.mcap_scan import Channel

        channels = {}
        try:
            for record in self._records():
                if isinstance(record, Channel) and record.id not in channels:
                    channels[record.id] = _Channel(record.id, record.topic, self._schemas.get(record.schema_id, ""))
        except Exception as error:
            self.damage = describe_error(error)
        self.connections = list(channels.values())
        self.stack = True

    def _records(self):
        from siwnet.ros.mcap_scan import Schema, scan

        self._schemas: dict[int, str] = getattr(self, "_schemas", {})
        with open(self.path, "rb") as file:
            for record in scan(file, record_size_limit=self.record_size_limit):
                if isinstance(record, Schema):
                    self._schemas[record.id] = record.name
                yield record

    def messages(self, connections):
        from siwnet.ros.mcap_scan import ChunkLost, Message

        wanted = {c.id: c for c in connections}
        for record in self._records():
            if isinstance(record, Message) and record.channel_id in wanted:
                data = record.data
                if record.damage is not None:
                    data = DamagedBytes(data)
                    data.damage = record.damage
                yield wanted[record.channel_id], record.log_time, data
            elif isinstance(record, ChunkLost):
                yield None, record.start_ns, LostMessages(record.reason)

    def close(self) -> None:
        self.stack = None


def describe_error(error: BaseException) -> str:
    """The error in one line of at most 300 characters."""
    text = " ".join(str(error).split())
    return text[:300] if text else type(error).__name__
