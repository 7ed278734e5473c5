"""Live ROS 2 over DDS without a ROS install: RoadFriction (and RoadFrictionTracks) out, camera images in.

ROS 2 names on the wire (the rmw layer's conventions, as rmw_cyclonedds applies them): a
topic /a/b is the DDS topic `rt/a/b`, a message pkg/msg/Name the type `pkg::msg::dds_::Name_`
(dds_types.py). The domain is ROS_DOMAIN_ID (default 0), and the Cyclone DDS configuration
comes from CYCLONEDDS_URI, which the DDS library reads itself, as in every Cyclone DDS
program. QoS as ROS 2's defaults: the publisher is reliable, keep last 10, volatile (rclcpp's
default publisher profile); the image subscription is best effort, keep last 5, volatile
(rmw_qos_profile_sensor_data, as camera drivers publish).
"""

from __future__ import annotations

import os
import time

import numpy as np

from siwnet.calibration.calibration import FrameError
from siwnet.ros import road_friction, road_friction_tracks
from siwnet.ros.bag_source import FrameStamps
from siwnet.ros.image_messages import COMPRESSED_IMAGE, RAW_IMAGE, frame_data
from siwnet.ros.mcap_output import record_stamp_ns
from siwnet.runtime import frames
from siwnet.stream.captured_frame import CapturedFrame, SourceError

POLL_S = 0.05  # a read waits this long for a message, so that a stop is seen at once


class DdsError(Exception):
    """DDS could not be started (a bad domain id or configuration); the message says why."""


def wire_topic(topic: str) -> str:
    """The DDS topic of a ROS 2 topic: `rt` + the absolute name."""
    if not topic.startswith("/") or "//" in topic or topic.endswith("/") or len(topic) < 2:
        raise DdsError(f"{topic!r} is not an absolute ROS 2 topic name such as /road/friction")
    if any(not (c.isalnum() or c in "_/") for c in topic):
        raise DdsError(f"{topic!r}: a ROS 2 topic name holds only letters, digits, _ and /")
    return "rt" + topic


def domain_id() -> int:
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    if not text.isdigit() or not 0 <= int(text) <= 232:
        raise DdsError(f"ROS_DOMAIN_ID={text!r}: expected a number from 0 to 232")
    return int(text)


def participant():
    from cyclonedds.domain import DomainParticipant

    try:
        return DomainParticipant(domain_id())
    except DdsError:
        raise
    except Exception as error:  # a bad CYCLONEDDS_URI, no usable network interface
        uri = os.environ.get("CYCLONEDDS_URI")
        where = f" (CYCLONEDDS_URI={uri})" if uri else ""
        raise DdsError(f"cannot start DDS on domain {domain_id()}{where}: {error}") from None


def publisher_qos():
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.History.KeepLast(10), Policy.Durability.Volatile
    )


def sensor_qos():
    from cyclonedds.core import Policy, Qos

    return Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)


class DdsOutput:
    """siwnet-stream's records as RoadFriction messages on a ROS 2 topic (an output of the stream loop).

    stamps: where the source keeps its frames' header stamps (a bag or a ROS 2 image topic), so
    that a consumer can match each RoadFriction to its image exactly; otherwise the record's
    capture time. tracks: the run's wheel track names, when it reports them: each record then
    also goes as RoadFrictionTracks, with the same stamp, on the topic + /tracks.
    """

    def __init__(
        self,
        topic: str,
        interval_level: float,
        stamps: FrameStamps | None = None,
        frame_id: str = "",
        tracks: tuple[str, ...] | None = None,
    ):
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic

        from siwnet.ros.dds_types import RoadFriction, RoadFrictionTracks

        self.topic = topic
        self.tracks = tracks
        self.tracks_topic = road_friction_tracks.tracks_topic(topic) if tracks else None
        tracks_wire = wire_topic(self.tracks_topic) if self.tracks_topic else None  # checked before DDS starts
        self._participant = participant()
        self._writer = DataWriter(
            self._participant, Topic(self._participant, wire_topic(topic), RoadFriction), qos=publisher_qos()
        )
        self._tracks_writer = None
        if tracks_wire is not None:
            self._tracks_writer = DataWriter(
                self._participant, Topic(self._participant, tracks_wire, RoadFrictionTracks), qos=publisher_qos()
            )
        self._type = RoadFriction
        self._tracks_type = RoadFrictionTracks
        self.interval_level = interval_level
        self.stamps = stamps
        self.frame_id = frame_id
        self.failures = 0

    def send(self, record) -> None:
        from siwnet.ros.dds_types import Header, Time

        known = self.stamps.get(record.frame) if self.stamps is not None and record.capture_utc else None
        stamp, frame_id = known if known is not None else (record_stamp_ns(record), self.frame_id)
        fields = road_friction.road_friction(
            stamp, frame_id, record.status, record.estimate, self.interval_level, record.error
        )
        header = Header(Time(**fields.pop("header")["stamp"]), frame_id)
        try:
            self._writer.write(self._type(header=header, **fields))
            if self._tracks_writer is not None:
                assert self.tracks is not None
                tracks = road_friction_tracks.road_friction_tracks(
                    stamp, frame_id, record.status, record.estimate, self.tracks, self.interval_level, record.error
                )
                del tracks["header"]
                self._tracks_writer.write(self._tracks_type(header=header, **tracks))
        except Exception:
            self.failures += 1  # a reader that cannot keep up: counted, the stream goes on

    def close(self) -> None:
        self._writer = None
        self._tracks_writer = None
        self._participant = None


class DdsSource:
    """Camera frames from a ROS 2 CompressedImage or Image topic; the newest frame wins, as for any camera.

    The message type is the one given (the topic's type cannot be asked without ROS): a
    topic name ending in /compressed is CompressedImage, any other Image, unless said.
    A read that finds no message within POLL_S returns None; the stream then writes stale
    records while the topic is quiet.
    """

    finite = False

    def __init__(
        self,
        topic: str,
        msgtype: str | None = None,
        max_pixels: int = frames.DEFAULT_MAX_PIXELS,
        expected_size: tuple[int, int] | None = None,
    ):
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from siwnet.ros import dds_types

        self.topic = topic
        self.msgtype = msgtype or (COMPRESSED_IMAGE if topic.rstrip("/").endswith("/compressed") else RAW_IMAGE)
        kind = dds_types.CompressedImage if self.msgtype == COMPRESSED_IMAGE else dds_types.Image
        self.max_pixels, self.expected_size = max_pixels, expected_size
        self._participant = participant()
        self._reader = DataReader(
            self._participant, Topic(self._participant, wire_topic(topic), kind), qos=sensor_qos()
        )
        self._condition = ReadCondition(self._reader, ViewState.Any | InstanceState.Any | SampleState.Any)
        self._waitset = WaitSet(self._participant)
        self._waitset.attach(self._condition)
        self.stamps = FrameStamps()

    def read(self) -> CapturedFrame | None:
        from cyclonedds.util import duration

        if self._reader is None:
            raise SourceError(f"ros2:{self.topic}: closed")
        message = self._take()
        if message is None:
            self._waitset.wait(duration(seconds=POLL_S))
            message = self._take()
            if message is None:
                return None
        stamp = int(message.header.stamp.sec) * 1_000_000_000 + int(message.header.stamp.nanosec)
        self.stamps.add(stamp, message.header.frame_id)
        # A stamp of 0 (a driver that does not stamp) says nothing: the arrival time is used then.
        times = dict(source_utc=stamp / 1e9 if stamp > 0 else None)
        try:
            data = frame_data(message, self.msgtype, self.max_pixels, self.expected_size)
        except FrameError as error:
            return CapturedFrame(error=str(error), **times)
        if isinstance(data, np.ndarray):
            return CapturedFrame(image=data, **times)
        return CapturedFrame(data=data, **times)

    def _take(self):
        """The next sample with data; a publisher that went away leaves samples without (InvalidSample)."""
        while True:
            samples = self._reader.take(N=1, condition=self._condition)
            if not samples:
                return None
            if hasattr(samples[0], "header"):
                return samples[0]

    def reconnect(self) -> None:
        time.sleep(POLL_S)  # the subscription never goes away: nothing to reconnect

    def close(self) -> None:
        self._reader = None
        self._waitset = None
        self._participant = None
