"""siwnet-stream's output record (docs/stream.md#records), as a JSON line and as a UDP datagram.

One record per estimate, error or stale interval; each is written with one write call of a
complete line and flushed, so a reader never sees half a record, and sent as one UDP datagram
(the same JSON without the newline). `schema` is the record format's version: a reader
checks it before trusting the field names.
"""

from __future__ import annotations

import errno
import json
import os
import socket
import sys
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TextIO

from siwnet.regular_files import OutputError
from siwnet.runtime.estimate import NUMBER_FIELDS, TRACK_FIELDS, Estimate, format_number
from siwnet.stream.file_sync import PeriodicSync, is_regular

SCHEMA_VERSION = 1
MAX_ERROR_CHARS = 300  # keeps every record well inside one datagram
MAX_RECORD_LINE = 64 * 1024  # bytes; a record is far shorter


@dataclass(frozen=True)
class StreamRecord:
    seq: int  # record number in this run, from 0
    status: str  # ok, late, error, stale (siwnet.stream.health)
    frame: int | None  # the frame's index in the stream (stale: the last frame seen, if any)
    capture_utc: str | None  # ISO 8601, UTC
    capture_mono: float | None  # the same instant on this host's monotonic clock (CLOCK_MONOTONIC), seconds
    time_source: str | None  # "source": the source's timestamp (a file's mtime); "arrival": when it was read
    position_s: float | None  # position in a video file
    estimate: Estimate | None = None  # ok and late records
    age_ms: float | None = None  # capture to record (stale: since the last frame arrived)
    latency_ms: float | None = None  # decode + warp + inference of this frame
    dropped: int = 0  # frames the model skipped since the last record (latest frame wins)
    error: str = ""
    self_test_skipped: bool = False  # written as "self_test": "skipped" (no key when the model was checked)
    tracks: bool = False  # the run reports wheel tracks: TRACK_FIELDS after `error` (null without numbers)

    def as_dict(self) -> dict:
        record = {"schema": SCHEMA_VERSION}
        for name, value in asdict(self).items():
            if name in ("self_test_skipped", "tracks"):
                continue
            if name != "estimate":
                record[name] = value
                continue
            for number in NUMBER_FIELDS:  # flat, in the record's field order
                text = format_number(getattr(self.estimate, number, None))
                record[number] = float(text) if text else None
        # Undecodable bytes (a file name's) as escapes: a record is always valid UTF-8.
        error = " ".join(self.error.split()).encode("utf-8", "backslashreplace").decode("utf-8")
        record["error"] = error if len(error) <= MAX_ERROR_CHARS else error[: MAX_ERROR_CHARS - 3] + "..."
        if self.tracks:  # the names and order of siwnet-infer's track columns
            estimates = getattr(self.estimate, "tracks", None) or {}
            for field in TRACK_FIELDS:
                number, _, track = field.rpartition("_")
                text = format_number(getattr(estimates.get(track), number, None))
                record[field] = float(text) if text else None
        if self.self_test_skipped:
            record["self_test"] = "skipped"
        return record

    def json_line(self) -> str:
        return json.dumps(self.as_dict(), ensure_ascii=False, allow_nan=False) + "\n"


def utc_text(unix_seconds: float) -> str:
    return datetime.fromtimestamp(unix_seconds, timezone.utc).isoformat(timespec="microseconds").replace("+00:00", "Z")


def round_ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(seconds * 1000.0, 3)


class JsonLinesOutput:
    """Records as JSON lines to a file (appended: a restarted service keeps what it wrote) or stdout.

    Each record is one write of a whole line, flushed at once (a kill loses nothing written);
    a regular file is fsynced once a second (stream/file_sync.py) and at the end.

    A regular file that is not empty is appended to only when its first line is one of these
    records (check_record_file): anything else is refused and left as it was. A last line cut
    short by a kill is ended first, so the next record starts on its own line. A FIFO with no
    reader is refused at once instead of blocking the start.
    """

    def __init__(self, path: Path | None):
        self.path = path
        self._sync: PeriodicSync | None = None
        if path is None:
            self._file: TextIO = sys.stdout
            return
        try:
            descriptor = os.open(
                path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC, 0o666
            )
        except OSError as error:
            if error.errno == errno.ENXIO:
                raise OutputError(
                    f"the record file {path} is a FIFO that no program reads; start its reader first"
                ) from None
            raise OutputError(f"cannot open the record file {path}: {error.strerror or error}") from None
        try:
            os.set_blocking(descriptor, True)
            regular = is_regular(descriptor)
            if regular:
                _end_last_line(descriptor, self._check_existing(path))
            self._begin(descriptor)
            self._file = os.fdopen(descriptor, "w", encoding="utf-8")
        except BaseException:
            os.close(descriptor)
            raise
        # A regular file reaches the disk once a second (stream/file_sync.py), never per record.
        self._sync = PeriodicSync(lambda: os.fsync(descriptor), name="siwnet-records-fsync") if regular else None

    def _check_existing(self, path: Path) -> bool:
        return check_record_file(path)

    def _begin(self, descriptor: int) -> None:
        """What a file of this format starts with (nothing for JSON lines)."""

    def _line(self, record: StreamRecord) -> str:
        return record.json_line()

    def send(self, record: StreamRecord) -> None:
        try:
            if self._sync is not None and self._sync.failure is not None:
                raise self._sync.failure
            self._file.write(self._line(record))
            self._file.flush()
        except BrokenPipeError:
            raise
        except OSError as error:
            raise OutputError(f"cannot write to {self.path or 'stdout'}: {error.strerror or error}") from None
        if self._sync is not None:
            self._sync.written()

    def close(self) -> None:
        """Close the file, fsynced; a write that already failed was reported by send(), so a failing
        final flush (a full disk) is not raised a second time."""
        if self.path is not None:
            if self._sync is not None:
                self._sync.close()
            try:
                self._file.flush()
                if self._sync is not None:
                    os.fsync(self._file.fileno())
            except OSError:
                pass
            try:
                self._file.close()
            except OSError:
                pass


def check_record_file(path: Path) -> bool:
    """Whether the file needs a newline before the next record (a last line cut short).

    OutputError when the file has content and its first line is not a record of this schema.
    """
    with open(path, "rb") as file:
        first = file.readline(MAX_RECORD_LINE + 1)
        if not first:
            return False
        try:
            record = json.loads(first)
            ok = (
                isinstance(record, dict)
                and record.get("schema") == SCHEMA_VERSION
                and "status" in record
                and "seq" in record
            )
        except (ValueError, RecursionError):
            ok = False
        if not ok:
            raise OutputError(
                f"{path} is not a siwnet-stream record file (its first line is not a schema "
                f"{SCHEMA_VERSION} record); it is left as it was: give another output file"
            )
        file.seek(-1, os.SEEK_END)
        return file.read(1) != b"\n"


def _end_last_line(descriptor: int, needed: bool) -> None:
    if needed:
        os.write(descriptor, b"\n")


def parse_host_port(text: str) -> tuple[str, int]:
    """HOST:PORT or [IPv6]:PORT; ValueError with the expected form."""
    host, _, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{text!r}: expected HOST:PORT, e.g. 127.0.0.1:5005")
    return host, int(port)


class UdpOutput:
    """Each record as one datagram to HOST:PORT. Fire and forget: a lost datagram is counted, never retried."""

    def __init__(self, target: str):
        host, port = parse_host_port(target)
        try:
            family, kind, protocol, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        except socket.gaierror as error:
            raise OutputError(f"UDP target {target}: cannot resolve {host} ({error.strerror})") from None
        self.address = address
        self._socket = socket.socket(family, kind, protocol)
        self.failures = 0

    def send(self, record: StreamRecord) -> None:
        try:
            self._socket.sendto(record.json_line().rstrip("\n").encode("utf-8"), self.address)
        except OSError:
            self.failures += 1  # no listener, no route: the vehicle network's problem, not a reason to stop

    def close(self) -> None:
        self._socket.close()
