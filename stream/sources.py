"""Where live frames come from: a watch folder, an MJPEG URL, or anything cv2.VideoCapture opens.

    source = open_source("http://127.0.0.1:8090/stream", read_timeout_s=1.0, settle_s=0.25)
    frame = source.read()   # a CapturedFrame, None when none is ready yet; EndOfStreamError at a file's end

open_source picks the kind from the argument:
- an existing folder: FolderSource, new image files in arrival order, each taken only once it
  has stopped changing (a file being written is never read half-way);
- an http(s) URL that serves multipart/x-mixed-replace (MJPEG): MjpegSource reads the JPEG
  parts itself, so that each frame goes through the runtime's checked decoder (a corrupt part
  becomes an error record instead of a concealed picture) at the reduced scale the
  calibration allows, and a frame the model never takes is never decoded;
- anything else: VideoSource, cv2.VideoCapture on a video file, a V4L2 device (/dev/videoN or
  an index) or a URL that OpenCV's FFmpeg backend opens (rtsp, other http streams).

A live source that fails raises SourceError; the capture thread then calls reconnect().
"""

from __future__ import annotations

import os
import socket
import sys
import time
import urllib.error
import urllib.request
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from siwnet.runtime import frames
from siwnet.runtime.frames import IMAGE_SUFFIXES

HEADER_LIMIT = 16 * 1024  # the headers of one MJPEG part; more means this is not an MJPEG stream
READ_CHUNK = 64 * 1024
FOLDER_POLL_S = 0.05  # a folder has no change notification in the standard library: look 20 times a second


class SourceError(Exception):
    """The source cannot be opened or stopped giving frames; the message says which and why."""


class EndOfStreamError(Exception):
    """A video file has no more frames."""


class NotMjpegError(Exception):
    """An http URL that does not serve multipart/x-mixed-replace: left to FFmpeg."""


@dataclass
class CapturedFrame:
    """One frame as it left the source: encoded bytes (decoded later, only if the model takes it)
    or a decoded BGR image, or the reason it could not be read. The capture thread fills in the
    index and the times."""

    data: bytes | None = None
    image: np.ndarray | None = None
    error: str | None = None
    source_utc: float | None = None  # the source's own wall-clock timestamp (Unix seconds), where it has one
    position_s: float | None = None  # position in a video file
    index: int = -1
    arrival_mono: float = 0.0
    capture_mono: float = 0.0
    capture_utc: float = 0.0
    time_source: str = "arrival"  # "source": capture times come from source_utc


def open_source(spec: str, read_timeout_s: float = 2.0, settle_s: float = 0.25):
    """The source an argument names (see the module docstring); SourceError when it cannot be opened."""
    if os.path.isdir(spec):
        return FolderSource(Path(spec), settle_s)
    if spec.lower().startswith(("http://", "https://")):
        try:
            return MjpegSource(spec, read_timeout_s)
        except NotMjpegError:
            pass
    return VideoSource(spec, read_timeout_s)


def describe_error(error: BaseException) -> str:
    """One line for a network or OS error (urllib wraps the useful part)."""
    reason = getattr(error, "reason", None) or getattr(error, "strerror", None) or error
    return " ".join(str(reason).split()) or type(error).__name__


class MjpegSource:
    """JPEG parts of a multipart/x-mixed-replace HTTP response, the usual IP camera stream."""

    finite = False

    def __init__(self, url: str, read_timeout_s: float):
        self.url = url
        self.read_timeout_s = read_timeout_s
        self._response = None
        self._connect()

    def _connect(self) -> None:
        try:
            response = urllib.request.urlopen(self.url, timeout=self.read_timeout_s)
        except (urllib.error.URLError, OSError, ValueError) as error:
            raise SourceError(f"cannot open {self.url}: {describe_error(error)}") from None
        content_type = response.headers.get_content_type()
        boundary = response.headers.get_param("boundary")
        if content_type != "multipart/x-mixed-replace" or not boundary:
            response.close()
            raise NotMjpegError(content_type)
        # Some cameras put the leading dashes into the header's boundary as well: match without them.
        self._delimiter = b"--" + str(boundary).lstrip("-").encode("latin-1")
        self._buffer = bytearray()
        self._response = response

    def reconnect(self) -> None:
        self.close()
        try:
            self._connect()
        except NotMjpegError as error:
            raise SourceError(f"{self.url} no longer serves an MJPEG stream (Content-Type {error})") from None

    def read(self) -> CapturedFrame:
        if self._response is None:
            raise SourceError(f"{self.url}: not connected")
        self._skip_to(self._delimiter)
        headers = self._read_until((b"\r\n\r\n", b"\n\n"), HEADER_LIMIT, "part headers")
        length = _content_length(headers)
        if length is None:
            body = self._read_until((self._delimiter,), frames.MAX_FILE_BYTES, "frame", keep_delimiter=True)
            body = body.rstrip(b"\r\n")
        elif length > frames.MAX_FILE_BYTES:
            raise SourceError(f"{self.url}: a part claims {length} bytes, more than a frame may have")
        else:
            body = self._read_exact(length)
        if not body:
            return CapturedFrame(error="empty frame in the stream (0 bytes)")
        return CapturedFrame(data=body)

    def _fill(self) -> None:
        try:
            chunk = self._response.read1(READ_CHUNK)
        except (socket.timeout, TimeoutError):
            raise SourceError(f"{self.url}: no data for {self.read_timeout_s:g} s") from None
        except (OSError, ValueError) as error:  # connection reset, or the response was closed under us
            raise SourceError(f"{self.url}: {describe_error(error)}") from None
        if not chunk:
            raise SourceError(f"{self.url}: the stream ended")
        self._buffer += chunk

    def _skip_to(self, delimiter: bytes) -> None:
        """Drop everything up to and including the delimiter's line."""
        while True:
            at = self._buffer.find(delimiter)
            if at >= 0:
                end = self._buffer.find(b"\n", at)
                if end >= 0:
                    del self._buffer[:end + 1]
                    return
            elif len(self._buffer) > len(delimiter):
                del self._buffer[:len(self._buffer) - len(delimiter)]  # keep a possibly split delimiter
            self._fill()

    def _read_until(self, ends: tuple[bytes, ...], limit: int, what: str, keep_delimiter: bool = False) -> bytes:
        searched = 0
        while True:
            found = [(at, end) for end in ends if (at := self._buffer.find(end, max(0, searched - len(end)))) >= 0]
            if found:
                at, end = min(found)
                data = bytes(self._buffer[:at])
                del self._buffer[:at if keep_delimiter else at + len(end)]
                return data
            searched = len(self._buffer)
            if searched > limit:
                raise SourceError(f"{self.url}: {what} longer than {limit} bytes: not an MJPEG stream")
            self._fill()

    def _read_exact(self, length: int) -> bytes:
        while len(self._buffer) < length:
            self._fill()
        data = bytes(self._buffer[:length])
        del self._buffer[:length]
        return data

    def close(self) -> None:
        if self._response is not None:
            self._response.close()
            self._response = None


def _content_length(headers: bytes) -> int | None:
    for line in headers.splitlines():
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            try:
                return max(0, int(value.strip()))
            except ValueError:
                return None
    return None


class VideoSource:
    """cv2.VideoCapture: a video file, a V4L2 device or a URL for OpenCV's FFmpeg backend."""

    def __init__(self, spec: str, read_timeout_s: float):
        self.spec = spec
        self.read_timeout_s = read_timeout_s
        self._capture = None
        if spec.isdigit() or spec.startswith("/dev/"):
            self.kind = "camera"
        elif "://" in spec:
            self.kind = "url"
        elif os.path.isfile(spec):
            self.kind = "file"
        else:
            raise SourceError(f"{spec}: no such file, folder, device or URL")
        self.finite = self.kind == "file"
        self._jpeg_packets, self._read = False, 0
        self._open()
        self._declared = int(self._capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.fps = self._capture.get(cv2.CAP_PROP_FPS) or 0.0

    def _open(self) -> None:
        timeout_ms = int(self.read_timeout_s * 1000)
        if self.kind == "camera":
            target = int(self.spec) if self.spec.isdigit() else self.spec
            backend = cv2.CAP_V4L2 if sys.platform.startswith("linux") else cv2.CAP_ANY
            capture = cv2.VideoCapture(target, backend)
            # The driver's queue would hand out old frames first: keep one.
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        elif self.kind == "url":
            capture = cv2.VideoCapture(self.spec, cv2.CAP_FFMPEG, [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms,
                                                                   cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms])
        else:
            capture = cv2.VideoCapture(self.spec)
            self._jpeg_packets = _hand_over_jpeg_packets(capture)
        if not capture.isOpened():
            capture.release()
            what = {"camera": "camera device", "url": "stream", "file": "video file"}[self.kind]
            raise SourceError(f"cannot open the {what} {self.spec} (OpenCV could not open it)")
        self._capture = capture

    def reconnect(self) -> None:
        self.close()
        self._open()

    def read(self) -> CapturedFrame:
        if self._capture is None:
            raise SourceError(f"{self.spec}: not open")
        ok, image = self._capture.read()
        if not ok or image is None:
            if self.finite and self._jpeg_packets and 0 <= self._read < self._declared:
                self._read = -1  # said once, then the end
                return CapturedFrame(error="the video file ends before its last frames (it has fewer than its "
                                           "header says): it was cut short")
            if self.finite:
                raise EndOfStreamError()
            raise SourceError(f"{self.spec}: no frame (the stream ended, stalled or the camera went away)")
        position = self._capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 if self.finite else None
        if self._jpeg_packets:
            self._read += self._read >= 0
            return CapturedFrame(data=image.tobytes(), position_s=position)
        return CapturedFrame(image=image, position_s=position)

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None


def _hand_over_jpeg_packets(capture) -> bool:
    """Have an MJPEG video file's frames come out as their JPEG bytes, not FFmpeg's decode of them.

    FFmpeg conceals damage: a frame cut short comes out with its missing part painted in,
    and nothing tells the reader. As bytes, each frame goes through the runtime's strict
    decoder and frame checks like any other JPEG frame. Other codecs stay decoded by FFmpeg.
    """
    if not capture.isOpened() or int(capture.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").upper() != b"MJPG":
        return False
    return bool(capture.set(cv2.CAP_PROP_FORMAT, -1))


class FolderSource:
    """New image files of a folder a recorder writes into, oldest first.

    Files present when the source opens are not new and are skipped. A file is taken once its
    size and modification time have stayed the same for settle_s (or it was last modified more
    than settle_s ago, as after a recorder's rename); hidden files and names without an image
    suffix (.tmp, .part) are never taken. Its modification time is the frame's capture time.
    """

    finite = False

    def __init__(self, folder: Path, settle_s: float, poll_s: float = FOLDER_POLL_S):
        self.folder = folder
        self.settle_s = settle_s
        self.poll_s = poll_s
        self._seen = set(self._names())
        self._pending: dict[str, tuple[tuple[int, int], float]] = {}  # name -> ((size, mtime_ns), unchanged since)
        self._ready: deque[tuple[str, int]] = deque()

    def _names(self) -> dict[str, os.DirEntry]:
        try:
            with os.scandir(self.folder) as entries:
                return {e.name: e for e in entries
                        if not e.name.startswith(".") and e.name.lower().endswith(IMAGE_SUFFIXES)
                        and e.is_file(follow_symlinks=False)}
        except OSError as error:
            raise SourceError(f"cannot read the folder {self.folder}: {describe_error(error)}") from None

    def reconnect(self) -> None:
        self._names()  # the folder is back (or SourceError again); what was seen stays seen

    def read(self) -> CapturedFrame | None:
        if not self._ready:
            self._scan()
        if not self._ready:
            time.sleep(self.poll_s)
            return None
        name, mtime_ns = self._ready.popleft()
        try:
            data = frames.read_frame_bytes(self.folder / name)
        except frames.FrameError as error:
            return CapturedFrame(error=f"{name}: {error}", source_utc=mtime_ns / 1e9)
        return CapturedFrame(data=data, source_utc=mtime_ns / 1e9)

    def _scan(self) -> None:
        entries = self._names()
        self._seen &= entries.keys()  # a name that was removed and written again is new again
        now_mono, now_utc = time.monotonic(), time.time()
        settled = []
        for name, entry in entries.items():
            if name in self._seen:
                continue
            try:
                status = entry.stat(follow_symlinks=False)
            except OSError:
                continue  # removed between the listing and the stat
            key = (status.st_size, status.st_mtime_ns)
            previous = self._pending.get(name)
            if now_utc - status.st_mtime >= self.settle_s:
                settled.append((status.st_mtime_ns, name))
            elif previous is None or previous[0] != key:
                self._pending[name] = (key, now_mono)
            elif now_mono - previous[1] >= self.settle_s:
                settled.append((status.st_mtime_ns, name))
        for mtime_ns, name in sorted(settled):
            self._seen.add(name)
            self._pending.pop(name, None)
            self._ready.append((name, mtime_ns))
        for name in list(self._pending):
            if name not in entries:
                del self._pending[name]

    def close(self) -> None:
        pass
