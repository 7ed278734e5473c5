"""RoadFriction messages (and annotated frames, friction per wheel track) into an MCAP file that Foxglove opens.

One message per siwnet-infer row or siwnet-stream record, on one topic, stamped with the
frame's time (header and log time alike), with the `ros2msg` schema and CDR encoding that
`ros2 bag record` writes. A run that reports wheel tracks also writes a RoadFrictionTracks
message beside each RoadFriction (same stamp and sequence) on the topic + /tracks. The file
is held under the same exclusive lock as the other result files; an existing file that is not
an MCAP file is refused and left as it was (never overwritten, never appended to), and an
MCAP file is written whole: a new run replaces it.

A kill or power cut at any moment leaves a file that MCAP stream readers read without repair
up to the cut: the open chunk is closed at least every CHUNK_INTERVAL_S (by a thread of its
own, so also when no message comes) and the file fsynced at most once a second
(stream/file_sync.py); the summary (statistics, indexes) is written at a clean end.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from siwnet.batch.output_lock import lock_output
from siwnet.regular_files import NotARegularFileError, OutputError
from siwnet.ros import road_friction, road_friction_tracks
from siwnet.runtime.estimate import Estimate
from siwnet.stream.file_sync import FSYNC_INTERVAL_S, PeriodicSync, is_regular
from siwnet.text_escape import escape_text

MCAP_MAGIC = b"\x89MCAP0\r\n"
IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
IMAGE_SCHEMA = "std_msgs/Header header\nstring format\nuint8[] data\n" + "".join(
    f"{'=' * 80}\nMSG: {name}\n{text}" for name, text in road_friction.DEPENDENCIES
)
# A chunk is closed when it holds this much, or when its oldest message is this old at the latest:
# a run that is killed leaves at most the last half second of messages unwritten.
CHUNK_BYTES = 16 * 1024
CHUNK_INTERVAL_S = 0.5


class McapFile:
    """A locked MCAP file with RoadFriction on one topic and, when asked, CompressedImage on another
    and RoadFrictionTracks (tracks: the run's track names) on the topic + /tracks."""

    def __init__(
        self,
        path: str | Path,
        topic: str = road_friction.DEFAULT_TOPIC,
        image_topic: str | None = None,
        inputs: Iterable[str | os.PathLike] = (),
        replace: bool = True,
        metadata: dict[str, str] | None = None,
        tracks: Sequence[str] | None = None,
    ):
        """replace=False: an existing MCAP file with messages is refused too (a restarted service
        must not lose what it wrote before). metadata: written as the file's `siwnet` metadata
        record (e.g. {"self_test": "skipped"}: the model's self-test was skipped)."""
        from mcap_ros2.writer import Writer

        self.path = Path(path)
        self.topic, self.image_topic = topic, image_topic
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            descriptor, existed = lock_output(self.path)
        except NotARegularFileError as error:
            raise OutputError(f"cannot write the output {error}") from None
        except OSError as error:
            raise OutputError(f"cannot write the output {self.path}: {error.strerror or error}") from None
        try:
            if existed:
                _refuse_another_kind(self.path, descriptor)
                _refuse_an_input(self.path, descriptor, inputs)
                if not replace and os.fstat(descriptor).st_size:
                    raise OutputError(
                        f"{self.path} exists: an MCAP file is written whole, never appended to; "
                        "give a new file name (with the date, for a service)"
                    )
            os.ftruncate(descriptor, 0)
        except BaseException:
            os.close(descriptor)
            raise
        self._file = os.fdopen(descriptor, "wb")
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES)
        self._schema = self._writer.register_msgdef(road_friction.TYPE_NAME, road_friction.schema_text())
        self._image_schema = self._writer.register_msgdef(IMAGE_TYPE, IMAGE_SCHEMA) if image_topic else None
        self.tracks = tuple(tracks) if tracks else None
        self.tracks_topic = road_friction_tracks.tracks_topic(topic) if self.tracks else None
        self._tracks_schema = (
            self._writer.register_msgdef(road_friction_tracks.TYPE_NAME, road_friction_tracks.schema_text())
            if self.tracks
            else None
        )
        if metadata:
            self._writer.add_metadata("siwnet", metadata)
        self._sequence = 0
        self._closed = False
        self._lock = threading.Lock()  # the writer is shared with the chunk thread
        self._regular = is_regular(descriptor)
        self._synced_at = time.monotonic()
        self._chunks = PeriodicSync(self._close_chunk, CHUNK_INTERVAL_S, name="siwnet-mcap-chunks")

    def _close_chunk(self) -> None:
        """Close the open chunk (readable after a kill from now on); fsync when the last is a second old."""
        with self._lock:
            if self._closed:
                return
            # mcap-ros2-support's Writer wraps mcap's, whose flush() ends the chunk in progress (mcap >= 1.6).
            self._writer._writer.flush()
        if not self._regular:
            return
        if time.monotonic() - self._synced_at < FSYNC_INTERVAL_S:
            self._chunks.written()  # not due yet: the next round syncs
            return
        self._synced_at = time.monotonic()
        os.fsync(self._file.fileno())

    def _written(self) -> None:
        self._file.flush()
        self._chunks.written()
        if self._chunks.failure is not None:
            raise self._chunks.failure

    def write_friction(
        self,
        stamp_ns: int,
        frame_id: str,
        status: str,
        estimate: Estimate | None,
        interval_level: float,
        reason: str = "",
    ) -> None:
        message = road_friction.road_friction(stamp_ns, frame_id, status, estimate, interval_level, reason)
        tracks = None
        if self.tracks is not None:
            tracks = road_friction_tracks.road_friction_tracks(
                stamp_ns, frame_id, status, estimate, self.tracks, interval_level, reason
            )
        with self._lock:
            self._writer.write_message(
                self.topic, self._schema, message, log_time=stamp_ns, publish_time=stamp_ns, sequence=self._sequence
            )
            if tracks is not None:  # the same sequence number: a reader pairs the two
                self._writer.write_message(
                    self.tracks_topic,
                    self._tracks_schema,
                    tracks,
                    log_time=stamp_ns,
                    publish_time=stamp_ns,
                    sequence=self._sequence,
                )
            self._sequence += 1
            self._written()

    def write_image(self, stamp_ns: int, frame_id: str, picture: np.ndarray) -> None:
        """The annotated frame as a JPEG CompressedImage (what Foxglove's image panel shows)."""
        ok, jpeg = cv2.imencode(".jpg", picture, [cv2.IMWRITE_JPEG_QUALITY, 85])
        if not ok:
            return
        message = {
            "header": {"stamp": road_friction.split_stamp(stamp_ns), "frame_id": frame_id},
            "format": "jpeg",
            "data": jpeg.tobytes(),
        }
        with self._lock:
            self._writer.write_message(
                self.image_topic,
                self._image_schema,
                message,
                log_time=stamp_ns,
                publish_time=stamp_ns,
                sequence=self._sequence,
            )
            self._written()

    def close(self) -> None:
        """Write the summary (statistics, chunk and message indexes) and the footer, fsynced."""
        if self._closed:
            return
        self._chunks.close()
        with self._lock:
            self._closed = True
            try:
                self._writer.finish()
                self._file.flush()
                if self._regular:
                    os.fsync(self._file.fileno())
            finally:
                self._file.close()


def _refuse_another_kind(path: Path, descriptor: int) -> None:
    head = os.pread(descriptor, len(MCAP_MAGIC), 0)
    if head and head != MCAP_MAGIC:
        raise OutputError(f"{path} exists and is not an MCAP file; it is left as it was: give another output file")


def _refuse_an_input(path: Path, descriptor: int, inputs: Iterable[str | os.PathLike]) -> None:
    output = os.fstat(descriptor)
    for name in inputs:
        candidates = [Path(name)]
        if candidates[0].is_dir():  # a ROS 2 bag folder: its storage files
            candidates = list(candidates[0].iterdir())
        for candidate in candidates:
            try:
                status = os.stat(candidate)
            except OSError:
                continue
            if (status.st_dev, status.st_ino) == (output.st_dev, output.st_ino):
                raise OutputError(
                    f"{path} is one of the inputs ({escape_text(os.fspath(name))}); give another output file"
                )


class McapResultWriter:
    """siwnet-infer's rows as RoadFriction messages: the ResultWriter interface over an McapFile.

    stamps: name -> (stamp in ns, frame_id) of every input; an MCAP file is written whole, so
    nothing is `done` from an earlier run.
    """

    def __init__(self, file: McapFile, stamps: dict[str, tuple[int, str]], interval_level: float):
        self.file = file
        self.stamps = stamps
        self.interval_level = interval_level
        self.done: set[str] = set()
        self.pictures = file.image_topic is not None  # the folder run keeps the frames and renders them

    def write(self, row) -> None:
        stamp, frame_id = self.stamps.get(row.name, (time.time_ns(), ""))
        self.file.write_friction(stamp, frame_id, row.status, row.estimate, self.interval_level, row.error)

    def write_picture(self, name: str, picture: np.ndarray) -> None:
        stamp, frame_id = self.stamps.get(name, (time.time_ns(), ""))
        self.file.write_image(stamp, frame_id, picture)

    def sort_rows(self, order) -> None:
        pass  # rows are written in input order and never resumed

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> McapResultWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def file_stamps(items: Iterable[tuple[str, os.PathLike]]) -> dict[str, tuple[int, str]]:
    """name -> (modification time in ns, "") for image files: their frames' times in an MCAP file."""
    stamps = {}
    for name, path in items:
        try:
            stamps[name] = (os.stat(path).st_mtime_ns, "")
        except OSError:
            stamps[name] = (0, "")
    return stamps


class McapRecordOutput:
    """siwnet-stream's records as RoadFriction messages in an MCAP file (an output of the stream loop).

    stamps: where the source keeps its frames' stamps (a bag or a ROS 2 topic), so that a
    message carries its frame's stamp to the nanosecond; otherwise the record's capture time.
    A stale record is stamped when it was made.
    """

    def __init__(self, file: McapFile, interval_level: float, stamps=None, frame_id: str = ""):
        self.file = file
        self.interval_level = interval_level
        self.stamps = stamps
        self.frame_id = frame_id

    def send(self, record) -> None:
        known = self.stamps.get(record.frame) if self.stamps is not None and record.capture_utc else None
        if known is not None:
            stamp, frame_id = known
        else:
            stamp, frame_id = record_stamp_ns(record), self.frame_id
        try:
            self.file.write_friction(stamp, frame_id, record.status, record.estimate, self.interval_level, record.error)
        except OSError as error:
            raise OutputError(f"cannot write to {self.file.path}: {error.strerror or error}") from None

    def close(self) -> None:
        self.file.close()


def record_stamp_ns(record) -> int:
    """A record's capture time in ns (its time of writing for a stale record, which has none)."""
    if not record.capture_utc:
        return time.time_ns()
    from datetime import datetime, timedelta, timezone

    moment = datetime.fromisoformat(record.capture_utc.replace("Z", "+00:00"))
    return (moment - datetime(1970, 1, 1, tzinfo=timezone.utc)) // timedelta(microseconds=1) * 1000
