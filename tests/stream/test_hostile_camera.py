"""Hostile MJPEG servers on 127.0.0.1: every failure is a reconnect with backoff, never the end of
the stream; every wait and every buffer is bounded; at the start, one line."""

from __future__ import annotations

import threading
import time

import pytest

from siwnet.stream.capture import Backoff, CaptureThread
from siwnet.stream.latest_frame import LatestFrame
from siwnet.stream.sources import SourceError, open_source


@pytest.fixture(scope="module")
def camera(mjpeg_server):
    return mjpeg_server


def good_stream(camera, jpegs, frames=None):
    """Script lines: the headers, then good parts at 20 fps (all of them, or `frames`)."""

    def serve(sock, stopped):
        sock.sendall(camera.HEADERS)
        sent = 0
        while not stopped.is_set() and (frames is None or sent < frames):
            sock.sendall(camera.part(jpegs[sent % len(jpegs)]))
            sent += 1
            time.sleep(0.05)

    return serve


class Capture:
    """A CaptureThread on a source; frames() collects what reaches the slot."""

    def __init__(self, source, backoff=None):
        self.slot, self.stop = LatestFrame(), threading.Event()
        self.thread = CaptureThread(source, self.slot, self.stop, backoff=backoff or Backoff(0.05, 0.3))
        self.taken = []
        self.problems = []
        self.thread.start()

    def run_for(self, seconds: float, until=None):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not (until and until(self)):
            frame, _ = self.slot.take(timeout=0.05)
            if frame is not None:
                self.taken.append(frame)
            if self.thread.problem and self.thread.problem not in self.problems:
                self.problems.append(self.thread.problem)
        return self

    def close(self):
        self.stop.set()
        self.thread.join(5.0)
        assert not self.thread.is_alive()


def good_frames(capture):
    return [f for f in capture.taken if f.error is None and f.data]


@pytest.mark.parametrize("bad", ["cut chunk", "bad status line", "too many headers"])
def test_http_client_errors_on_a_live_stream_are_reconnects(camera, small_jpegs, bad):
    def script(number, sock, stopped):
        if number == 0:  # good frames, then the connection ends: the stream reconnects
            if bad == "cut chunk":  # a chunked response cut in the middle of a chunk
                sock.sendall(
                    camera.HEADERS.replace(b"HTTP/1.0", b"HTTP/1.1").replace(
                        b"\r\n\r\n", b"\r\nTransfer-Encoding: chunked\r\n\r\n"
                    )
                )
                for jpeg in small_jpegs[:2]:
                    data = camera.part(jpeg)
                    sock.sendall(b"%x\r\n" % len(data) + data + b"\r\n")
                    time.sleep(0.05)
                sock.sendall(b"ffff\r\n" + b"x" * 100)
                return
            good_stream(camera, small_jpegs, frames=2)(sock, stopped)
        elif number == 1 and bad == "bad status line":
            sock.sendall(b"\x00\x01garbage\r\n\r\n")
        elif number == 1 and bad == "too many headers":
            sock.sendall(camera.HEADERS[:-2] + b"".join(b"X-%d: y\r\n" % i for i in range(150)) + b"\r\n")
        else:
            good_stream(camera, small_jpegs)(sock, stopped)

    needed = 2 if bad == "cut chunk" else 3  # the bad connection and a good one after it
    with camera.ScriptedCamera(script) as server:
        capture = Capture(open_source(server.url, read_timeout_s=1.0))
        try:
            capture.run_for(10, until=lambda c: server.connections >= needed and len(good_frames(c)) >= 4)
        finally:
            capture.close()
    assert capture.thread.failure is None, capture.thread.failure
    assert server.connections >= needed and len(good_frames(capture)) >= 4
    said = {
        "cut chunk": "broken HTTP response (IncompleteRead)",
        "bad status line": "a malformed HTTP response (BadStatusLine: \\x00\\x01garbage)",
        "too many headers": "a malformed HTTP response (HTTPException: got more than 100 headers)",
    }[bad]
    assert any(said in problem for problem in capture.problems), capture.problems


@pytest.mark.parametrize(
    "reply,reason",
    [
        (b"\x00\x01garbage\r\n\r\n", r"cannot open .*: a malformed HTTP response \(BadStatusLine"),
        (
            b"HTTP/1.0 200 OK\r\n" + b"".join(b"X-%d: y\r\n" % i for i in range(150)) + b"\r\n",
            "got more than 100 headers",
        ),
    ],
)
def test_a_garbled_response_at_the_start_is_a_source_error(camera, reply, reason):
    with (
        camera.ScriptedCamera(lambda number, sock, stopped: sock.sendall(reply)) as server,
        pytest.raises(SourceError, match=reason),
    ):
        open_source(server.url, read_timeout_s=1.0)


def test_a_boundary_then_endless_bytes_without_a_newline_is_cut_off_and_reconnected(camera, small_jpegs):
    def script(number, sock, stopped):
        if number == 0:
            sock.sendall(camera.HEADERS + b"--" + camera.BOUNDARY.encode())
            chunk = b"x" * 65536
            for _ in range(2000):  # 128 MiB, never a newline
                if stopped.is_set():
                    return
                sock.sendall(chunk)
        else:
            good_stream(camera, small_jpegs)(sock, stopped)

    with camera.ScriptedCamera(script) as server:
        capture = Capture(open_source(server.url, read_timeout_s=1.0))
        try:
            capture.run_for(10, until=lambda c: len(good_frames(c)) >= 2)
            buffered = len(capture.thread.source._buffer)
        finally:
            capture.close()
    assert any("boundary line longer than" in p for p in capture.problems), capture.problems
    assert len(good_frames(capture)) >= 2 and buffered < 1 << 20


def test_a_body_that_trickles_in_a_byte_at_a_time_is_a_reconnect(camera, small_jpegs):
    def script(number, sock, stopped):
        if number == 0:
            sock.sendall(camera.HEADERS + camera.part(b"", length=5000)[:-2])
            while not stopped.is_set():
                sock.sendall(b"x")
                time.sleep(0.01)
        else:
            good_stream(camera, small_jpegs)(sock, stopped)

    with camera.ScriptedCamera(script) as server:
        capture = Capture(open_source(server.url, read_timeout_s=0.5))
        try:
            capture.run_for(10, until=lambda c: len(good_frames(c)) >= 2)
        finally:
            capture.close()
    assert any("a part took longer than 1 s to arrive" in p for p in capture.problems), capture.problems
    assert len(good_frames(capture)) >= 2


def test_headers_that_trickle_in_a_byte_at_a_time_are_cut_off_at_the_connect_limit(camera):
    def script(number, sock, stopped):
        for byte in camera.HEADERS[:-2] + b"X-Slow: " + b"y" * 10000:
            if stopped.is_set():
                return
            sock.sendall(bytes([byte]))
            time.sleep(0.01)

    with camera.ScriptedCamera(script) as server:
        start = time.monotonic()
        with pytest.raises(SourceError, match="no complete HTTP response within 0.6 s"):
            open_source(server.url, read_timeout_s=0.5, connect_timeout_s=0.6)
        assert time.monotonic() - start < 2.0


@pytest.mark.slow
def test_a_camera_that_fails_after_each_connect_is_not_hammered(camera):
    """Each connection claims a 500 MB part: the backoff grows, as it resets only after a good frame."""

    def script(number, sock, stopped):
        sock.sendall(camera.HEADERS + camera.part(b"", length=500_000_000)[:-2])
        stopped.wait(5)

    with camera.ScriptedCamera(script) as server:
        capture = Capture(open_source(server.url, read_timeout_s=1.0), backoff=Backoff(0.05, 1.0))
        try:
            capture.run_for(2.5)
        finally:
            capture.close()
    # 0.05 + 0.1 + 0.2 + 0.4 + 0.8 + 1.0 s: at most 6 reconnects in 2.5 s (about 40 with a reset per connect).
    assert 2 <= capture.thread.reconnects <= 6, capture.thread.reconnects
    assert any("claims 500000000 bytes" in p for p in capture.problems)


def test_a_negative_content_length_is_refused_not_read_as_an_empty_frame(camera, small_jpegs):
    def script(number, sock, stopped):
        sock.sendall(camera.HEADERS)
        while not stopped.is_set():
            sock.sendall(camera.part(small_jpegs[0], length=-5))
            time.sleep(0.05)

    with camera.ScriptedCamera(script) as server:
        capture = Capture(open_source(server.url, read_timeout_s=1.0))
        try:
            capture.run_for(1.0)
        finally:
            capture.close()
    assert not any(f.error and "empty frame" in f.error for f in capture.taken)
    assert any("negative length (-5 bytes)" in p for p in capture.problems), capture.problems
