"""A live camera stand-in: JPEG frames served as an MJPEG stream (multipart/x-mixed-replace) on 127.0.0.1.

    python benchmarks/mjpeg_server.py FRAMES_DIR [--fps 30] [--port 8090]   # then: siwnet-stream http://127.0.0.1:8090/

Each client gets the frames in a loop at the given rate, each part with its Content-Length,
as IP cameras send them. The benchmark and the stream tests use the class: stop() takes the
camera away (open connections are closed, new ones refused) and start() brings it back on
the same port; `corrupt` holds frame numbers sent cut short.

ScriptedCamera is the hostile kind for the tests: each connection is served by a function of
its number and its socket, so a test can send a broken chunk, a garbled status line, bytes a
byte at a time, or a good stream after a bad one.
"""

from __future__ import annotations

import argparse
import http.server
import socket
import threading
import time
from pathlib import Path

BOUNDARY = "siwnetframe"


def corrupted(jpeg: bytes) -> bytes:
    """The frame cut short half-way, as a stream that loses bytes delivers it."""
    return jpeg[: len(jpeg) // 2]


class MjpegServer:
    def __init__(self, frames: list[bytes], fps: float = 30.0, port: int = 0, content_length: bool = True):
        if not frames:
            raise ValueError("no frames to serve")
        self.frames = frames
        self.fps = fps
        self.port = port
        self.content_length = content_length  # False: parts end only at the next boundary, as some cameras send
        self.corrupt: set[int] = set()  # frame numbers (counted per client from 0) sent damaged
        self.sent = 0
        self._server: http.server.ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self._generation = 0  # stop() ends the connections of the current generation only

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/stream"

    def start(self) -> MjpegServer:
        owner = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                owner._serve(self.wfile)

            def log_message(self, *args):
                pass

        class Server(http.server.ThreadingHTTPServer):
            allow_reuse_address = True
            daemon_threads = True

        self._server = Server(("127.0.0.1", self.port), Handler)
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(
            target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, name="mjpeg-server", daemon=True
        )
        self._thread.start()
        return self

    def _serve(self, out) -> None:
        period = 1.0 / self.fps
        start = time.monotonic()
        number = 0
        generation = self._generation
        while generation == self._generation:
            jpeg = self.frames[number % len(self.frames)]
            if number in self.corrupt:
                jpeg = corrupted(jpeg)
            length = f"Content-Length: {len(jpeg)}\r\n" if self.content_length else ""
            part = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\n{length}\r\n".encode()
            try:
                out.write(part + jpeg + b"\r\n")
                out.flush()
            except OSError:
                return  # the client went away
            self.sent += 1
            number += 1
            delay = start + number * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                start = time.monotonic() - number * period  # behind: do not send a burst to catch up

    def stop(self) -> None:
        """Close the server and its open connections: the camera is gone until start()."""
        self._generation += 1
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
            # Handler threads notice the new generation on their next frame and close their sockets.
            time.sleep(2.0 / self.fps)

    def __enter__(self) -> MjpegServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


HEADERS = (f"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary={BOUNDARY}\r\n\r\n").encode()


def part(jpeg: bytes, length: int | None = None) -> bytes:
    """One MJPEG part with its Content-Length (`length` to claim another one)."""
    claimed = len(jpeg) if length is None else length
    return f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {claimed}\r\n\r\n".encode() + jpeg + b"\r\n"


class ScriptedCamera:
    """A TCP server on 127.0.0.1 whose connection number n (from 0) is served by script(n, sock).

    The request is read first (up to its blank line); the socket is closed when script returns.
    `connections` counts the connections accepted.
    """

    def __init__(self, script):
        self.script = script
        self.connections = 0
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(0.1)
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._accept, name="scripted-camera", daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self._listener.getsockname()[1]}/stream"

    def _accept(self) -> None:
        while not self._stopped.is_set():
            try:
                sock, _ = self._listener.accept()
            except OSError:
                continue
            number, self.connections = self.connections, self.connections + 1
            threading.Thread(target=self._serve, args=(number, sock), daemon=True).start()

    def _serve(self, number: int, sock: socket.socket) -> None:
        with sock:
            try:
                sock.settimeout(5.0)
                request = b""
                while b"\r\n\r\n" not in request:
                    data = sock.recv(4096)
                    if not data:
                        return
                    request += data
                self.script(number, sock, self._stopped)
            except OSError:
                pass  # the client went away

    def __enter__(self) -> ScriptedCamera:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stopped.set()
        self._thread.join(2.0)
        self._listener.close()


def read_frames(folder: Path) -> list[bytes]:
    return [path.read_bytes() for path in sorted(folder.glob("*.jpg"))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("frames", type=Path, help="folder of .jpg frames, served in name order, in a loop")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--port", type=int, default=8090)
    args = parser.parse_args()
    server = MjpegServer(read_frames(args.frames), args.fps, args.port).start()
    print(f"serving {len(server.frames)} frames at {args.fps:g} fps on {server.url}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        server.stop()


if __name__ == "__main__":
    main()
