"""MJPEG over HTTP (multipart/x-mixed-replace), the usual IP camera stream, read part by part.

The JPEG parts are read here rather than by FFmpeg, so that each frame goes through the runtime's
checked decoder (a corrupt part becomes an error record instead of a concealed picture) at the
reduced scale the calibration allows, and a frame the model never takes is never decoded.
"""

from __future__ import annotations

import http.client
import socket
import threading
import time
import urllib.error
import urllib.request

from siwnet.runtime import frames
from siwnet.stream.captured_frame import CapturedFrame, SourceError, describe_error

HEADER_LIMIT = 16 * 1024  # the headers of one MJPEG part, or its boundary line; more means this is not MJPEG
READ_CHUNK = 64 * 1024


class NotMjpegError(Exception):
    """An http URL that does not serve multipart/x-mixed-replace: left to FFmpeg."""


class MjpegSource:
    """JPEG parts of a multipart/x-mixed-replace HTTP response, the usual IP camera stream.

    Every wait is bounded: a connection must deliver its HTTP headers within connect_timeout_s
    and each part (boundary, headers and body) must arrive within part_timeout_s, however
    slowly the bytes trickle in; every buffer and line has a size limit; a malformed
    response (a broken chunk, a garbled status line, too many headers) is a SourceError like
    a lost connection, so the capture thread reconnects.
    """

    finite = False

    def __init__(
        self,
        url: str,
        read_timeout_s: float,
        part_timeout_s: float | None = None,
        connect_timeout_s: float | None = None,
    ):
        self.url = url
        self.read_timeout_s = read_timeout_s
        self.part_timeout_s = part_timeout_s if part_timeout_s is not None else 2 * read_timeout_s
        self.connect_timeout_s = 2 * read_timeout_s
        self._response = None
        self._part_deadline = float("inf")
        self._connect(self.connect_timeout_s if connect_timeout_s is None else connect_timeout_s)

    def _connect(self, limit_s: float) -> None:
        sockets: list[socket.socket] = []
        opener = urllib.request.build_opener(
            _SocketKeeping(sockets, http.client.HTTPConnection), _SocketKeeping(sockets, http.client.HTTPSConnection)
        )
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
        except TimeoutError:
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
                    del self._buffer[: end + 1]
                    return
                if len(self._buffer) > HEADER_LIMIT:
                    raise SourceError(
                        f"{self.url}: a boundary line longer than {HEADER_LIMIT} bytes: not an MJPEG stream"
                    )
            elif len(self._buffer) > len(delimiter):
                dropped += len(self._buffer) - len(delimiter)
                del self._buffer[: len(self._buffer) - len(delimiter)]  # keep a possibly split delimiter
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
                del self._buffer[: at if keep_delimiter else at + len(end)]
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
