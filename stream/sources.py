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
  an index) or a URL that OpenCV's FFmpeg backend opens (rtsp, other http streams). An MJPEG
  file hands over its JPEG frames to the strict decoder; a file of any other codec is read
  through PyAV instead (video_file.CheckedVideoFile), which reports the frames FFmpeg
  conceals damage in.

A live source that fails raises SourceError; the capture thread then calls reconnect().
"""

from __future__ import annotations

import http.client
import os
import socket
import stat
import sys
import threading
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
from siwnet.stream.folder_events import FolderEvents, FolderGoneError
from siwnet.text_escape import escape_text

HEADER_LIMIT = 16 * 1024  # the headers of one MJPEG part, or its boundary line; more means this is not MJPEG
READ_CHUNK = 64 * 1024
FOLDER_POLL_S = 0.05  # how often files still being written are looked at again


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


def open_source(spec: str, read_timeout_s: float = 2.0, settle_s: float = 0.25,
                connect_timeout_s: float | None = None):
    """The source an argument names (see the module docstring); SourceError when it cannot be opened.

    connect_timeout_s bounds the first connection of an MJPEG URL, headers included (default:
    the MJPEG source's own limit); a caller with a deadline passes what is left of it.
    """
    if os.path.isdir(spec):
        return FolderSource(Path(spec), settle_s)
    if spec.lower().startswith(("http://", "https://")):
        try:
            return MjpegSource(spec, read_timeout_s, connect_timeout_s=connect_timeout_s)
        except NotMjpegError:
            pass
    source = VideoSource(spec, read_timeout_s)
    if source.kind == "file" and not source.jpeg_packets:
        from siwnet.stream.video_file import CheckedVideoFile  # imports this module

        source.close()
        return CheckedVideoFile(spec, source.codec)
    return source


def describe_error(error: BaseException) -> str:
    """One line for a network or OS error (urllib wraps the useful part)."""
    reason = getattr(error, "reason", None) or getattr(error, "strerror", None) or error
    if isinstance(reason, http.client.HTTPException):
        reason = f"a malformed HTTP response ({type(reason).__name__}: {' '.join(str(reason).split())[:80]})"
    return escape_text(" ".join(str(reason).split())[:300]) or type(error).__name__


class MjpegSource:
    """JPEG parts of a multipart/x-mixed-replace HTTP response, the usual IP camera stream.

    Every wait is bounded: a connection must deliver its HTTP headers within connect_timeout_s
    and each part (boundary, headers and body) must arrive within part_timeout_s, however
    slowly the bytes trickle in; every buffer and line has a size limit; a malformed
    response (a broken chunk, a garbled status line, too many headers) is a SourceError like
    a lost connection, so the capture thread reconnects.
    """

    finite = False

    def __init__(self, url: str, read_timeout_s: float, part_timeout_s: float | None = None,
                 connect_timeout_s: float | None = None):
        self.url = url
        self.read_timeout_s = read_timeout_s
        self.part_timeout_s = part_timeout_s if part_timeout_s is not None else 2 * read_timeout_s
        self.connect_timeout_s = 2 * read_timeout_s
        self._response = None
        self._part_deadline = float("inf")
        self._connect(self.connect_timeout_s if connect_timeout_s is None else connect_timeout_s)

    def _connect(self, limit_s: float) -> None:
        sockets: list[socket.socket] = []
        opener = urllib.request.build_opener(_SocketKeeping(sockets, http.client.HTTPConnection),
                                             _SocketKeeping(sockets, http.client.HTTPSConnection))
        # A server that sends its headers a byte at a time never trips the socket timeout: cut it off.
        expired = threading.Event()
        watchdog = threading.Timer(max(limit_s, 0.0), _shut, (sockets, expired))
        watchdog.daemon = True
        watchdog.start()
        try:
            response = opener.open(self.url, timeout=min(self.read_timeout_s, max(limit_s, 0.01)))
        except (urllib.error.URLError, OSError, ValueError, http.client.HTTPException) as error:
            if expired.is_set():
                raise SourceError(f"cannot open {self.url}: no complete HTTP response within {limit_s:g} s") from None
            raise SourceError(f"cannot open {self.url}: {describe_error(error)}") from None
        finally:
            watchdog.cancel()
        if expired.is_set():
            response.close()
            raise SourceError(f"cannot open {self.url}: no complete HTTP response within {limit_s:g} s")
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
            self._connect(self.connect_timeout_s)
        except NotMjpegError as error:
            raise SourceError(f"{self.url} no longer serves an MJPEG stream (Content-Type {error})") from None

    def read(self) -> CapturedFrame:
        if self._response is None:
            raise SourceError(f"{self.url}: not connected")
        self._part_deadline = float("inf")
        self._skip_to(self._delimiter)
        # The wait for the boundary is the camera's frame interval; from there the part must come in time.
        self._part_deadline = time.monotonic() + self.part_timeout_s
        headers = self._read_until((b"\r\n\r\n", b"\n\n"), HEADER_LIMIT, "part headers")
        length = _content_length(headers)
        if length is None:
            body = self._read_until((self._delimiter,), frames.MAX_FILE_BYTES, "frame", keep_delimiter=True)
            body = body.rstrip(b"\r\n")
        elif length < 0:
            raise SourceError(f"{self.url}: a part claims a negative length ({length} bytes)")
        elif length > frames.MAX_FILE_BYTES:
            raise SourceError(f"{self.url}: a part claims {length} bytes, more than a frame may have")
        else:
            body = self._read_exact(length)
        if not body:
            return CapturedFrame(error="empty frame in the stream (0 bytes)")
        return CapturedFrame(data=body)

    def _fill(self) -> None:
        if time.monotonic() > self._part_deadline:
            raise SourceError(f"{self.url}: a part took longer than {self.part_timeout_s:g} s to arrive")
        try:
            chunk = self._response.read1(READ_CHUNK)
        except (socket.timeout, TimeoutError):
            raise SourceError(f"{self.url}: no data for {self.read_timeout_s:g} s") from None
        except (OSError, ValueError) as error:  # connection reset, or the response was closed under us
            raise SourceError(f"{self.url}: {describe_error(error)}") from None
        except http.client.HTTPException as error:  # a chunk cut short, a malformed chunk size
            raise SourceError(f"{self.url}: broken HTTP response ({type(error).__name__})") from None
        if not chunk:
            raise SourceError(f"{self.url}: the stream ended")
        self._buffer += chunk

    def _skip_to(self, delimiter: bytes) -> None:
        """Drop everything up to and including the delimiter's line (at most HEADER_LIMIT bytes long).

        Bytes without a boundary are dropped as they come, up to a frame's worth: more means the
        stream is not MJPEG any more."""
        dropped = 0
        while True:
            at = self._buffer.find(delimiter)
            if at >= 0:
                del self._buffer[:at]  # what came before is not wanted, and is never searched again
                end = self._buffer.find(b"\n")
                if end >= 0:
                    del self._buffer[:end + 1]
                    return
                if len(self._buffer) > HEADER_LIMIT:
                    raise SourceError(f"{self.url}: a boundary line longer than {HEADER_LIMIT} bytes: "
                                      "not an MJPEG stream")
            elif len(self._buffer) > len(delimiter):
                dropped += len(self._buffer) - len(delimiter)
                del self._buffer[:len(self._buffer) - len(delimiter)]  # keep a possibly split delimiter
                if dropped > frames.MAX_FILE_BYTES:
                    raise SourceError(f"{self.url}: no part boundary in {dropped} bytes: not an MJPEG stream")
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
    """The part's Content-Length (negative as sent: the caller refuses it), None when it has none."""
    for line in headers.splitlines():
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            try:
                return int(value.strip())
            except ValueError:
                return None
    return None


def _SocketKeeping(sockets: list, connection: type):
    """A urllib handler whose connections record their sockets, so that a watchdog can shut them."""

    class Connection(connection):
        def connect(self):
            super().connect()
            sockets.append(self.sock)

    if connection is http.client.HTTPSConnection:
        class SecureHandler(urllib.request.HTTPSHandler):
            def https_open(self, request):
                extra = {"check_hostname": self._check_hostname} if hasattr(self, "_check_hostname") else {}
                return self.do_open(Connection, request, context=self._context, **extra)

        return SecureHandler()

    class PlainHandler(urllib.request.HTTPHandler):
        def http_open(self, request):
            return self.do_open(Connection, request)

    return PlainHandler()


def _shut(sockets: list, expired: threading.Event) -> None:
    expired.set()
    for sock in sockets:
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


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
        self.jpeg_packets, self._read = False, 0
        self.codec = ""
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
            fourcc = int(capture.get(cv2.CAP_PROP_FOURCC)) if capture.isOpened() else 0
            self.codec = fourcc.to_bytes(4, "little").decode("ascii", "replace").strip("\x00 ").upper() or "unknown"
            # FFmpeg conceals damage without saying so: an MJPEG file's frames come out as their JPEG
            # bytes instead, for the runtime's strict decoder and frame checks (other codecs: PyAV).
            self.jpeg_packets = self.codec == "MJPG" and bool(capture.set(cv2.CAP_PROP_FORMAT, -1))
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
            if self.finite and self.jpeg_packets and 0 <= self._read < self._declared:
                self._read = -1  # said once, then the end
                return CapturedFrame(error="the video file ends before its last frames (it has fewer than its "
                                           "header says): it was cut short")
            if self.finite:
                raise EndOfStreamError()
            raise SourceError(f"{self.spec}: no frame (the stream ended, stalled or the camera went away)")
        position = self._capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0 if self.finite else None
        if self.jpeg_packets:
            self._read += self._read >= 0
            return CapturedFrame(data=image.tobytes(), position_s=position)
        return CapturedFrame(image=image, position_s=position)

    def close(self) -> None:
        if self._capture is not None:
            self._capture.release()
            self._capture = None


class FolderSource:
    """New image files of a folder a recorder writes into, oldest first.

    Files present when the source opens are not new and are skipped. A file is taken once its
    size and modification time have stayed the same for settle_s (or it was last modified more
    than settle_s ago, as after a recorder's rename); hidden files and names without an image
    suffix (.tmp, .part) are never taken. Its modification time is the frame's capture time.

    The folder is listed once; after that the kernel says which names changed (inotify,
    siwnet.stream.folder_events), so only those are looked at and the cost of waiting does
    not grow with the old files. Where there is no inotify, the folder is listed again only
    when its own modification time says that names were added or removed.
    """

    finite = False

    def __init__(self, folder: Path, settle_s: float, poll_s: float = FOLDER_POLL_S):
        self.folder = folder
        self.settle_s = settle_s
        self.poll_s = poll_s
        self._seen = set(self._names())
        self._pending: dict[str, tuple[tuple[int, int], float]] = {}  # name -> ((size, mtime_ns), unchanged since)
        self._ready: deque[tuple[str, int]] = deque()
        self._changed: set[str] = set()  # names the kernel reported since the last scan
        self._relist = False
        self._listed_mtime_ns = self._folder_mtime_ns()
        self._events = self._watch()

    def _watch(self):
        try:
            return FolderEvents.open(self.folder)
        except OSError as error:
            raise SourceError(f"cannot watch the folder {self.folder}: {describe_error(error)}") from None

    def _names(self) -> dict[str, os.DirEntry]:
        try:
            with os.scandir(self.folder) as entries:
                return {e.name: e for e in entries if _is_frame_name(e.name) and e.is_file(follow_symlinks=False)}
        except OSError as error:
            raise SourceError(f"cannot read the folder {self.folder}: {describe_error(error)}") from None

    def _folder_mtime_ns(self) -> int | None:
        try:
            return os.stat(self.folder).st_mtime_ns
        except OSError:
            return None

    def reconnect(self) -> None:
        self._names()  # the folder is back (or SourceError again); what was seen stays seen
        if self._events is not None:
            self._events.close()
        self._events = self._watch()
        self._relist = True

    def read(self) -> CapturedFrame | None:
        if not self._ready:
            self._scan()
        if not self._ready:
            self._wait()
            return None
        name, mtime_ns = self._ready.popleft()
        shown = escape_text(name)
        try:
            data = frames.read_frame_bytes(self.folder / name)
        except frames.FrameError as error:
            return CapturedFrame(error=f"{shown}: {error}", source_utc=mtime_ns / 1e9)
        return CapturedFrame(data=data, source_utc=mtime_ns / 1e9)

    def _wait(self) -> None:
        """Up to poll_s for something to change (files still settling are looked at again after it)."""
        if self._events is None:
            time.sleep(self.poll_s)
            mtime_ns = self._folder_mtime_ns()
            # A name added within the folder's timestamp granularity of the last listing leaves its
            # time unchanged: list again while the folder changed in the last second.
            if mtime_ns != self._listed_mtime_ns or (mtime_ns is not None and time.time() - mtime_ns / 1e9 < 1.0):
                self._relist = True
            return
        try:
            names = self._events.read(self.poll_s)
        except FolderGoneError:
            raise SourceError(f"the folder {self.folder} was removed or moved") from None
        except OSError as error:
            raise SourceError(f"cannot watch the folder {self.folder}: {describe_error(error)}") from None
        if names is None:
            self._relist = True  # the kernel's queue overflowed: anything may have changed
        else:
            self._changed |= names

    def _scan(self) -> None:
        now_mono, now_utc = time.monotonic(), time.time()
        if self._relist:
            self._relist = False
            self._listed_mtime_ns = self._folder_mtime_ns()
            listed = self._names()
            self._seen &= listed.keys()  # a name that was removed and written again is new again
            candidates = listed.keys() - self._seen
        else:
            changed, self._changed = self._changed, set()
            candidates = {name for name in changed | self._pending.keys() if _is_frame_name(name)}
        settled = []
        for name in candidates:
            try:
                status = os.lstat(self.folder / name)
            except OSError:  # removed: a name written again later is new again
                self._seen.discard(name)
                self._pending.pop(name, None)
                continue
            if not stat.S_ISREG(status.st_mode):
                self._pending.pop(name, None)
                continue
            if name in self._seen:
                continue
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

    def close(self) -> None:
        if self._events is not None:
            self._events.close()
            self._events = None


def _is_frame_name(name: str) -> bool:
    return not name.startswith(".") and name.lower().endswith(IMAGE_SUFFIXES)
