"""The small HTTP server both pages run on: a route table of JSON handlers and the page's files.

http.server's ThreadingHTTPServer, so a base install gains no web framework. On 127.0.0.1
(the default) the server refuses requests whose Host header names another machine (a web
page elsewhere cannot then reach it through DNS rebinding). On any other address it serves
only with a token (page_access.py): a request without it gets 401 and reaches no handler.
A request that changes something must carry a JSON body, which a browser sends to another
origin only after a CORS preflight this server never grants.
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np

from siwnet.web.page_access import LOGIN_PATH, PageAccess

MAX_BODY_BYTES = 64 * 1024  # the largest request body the API takes; its JSON is a few hundred bytes
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
}


class WebRequestError(ValueError):
    """A request the API refuses; str is the one-line message the page shows, status its HTTP status."""

    def __init__(self, message: str, status: int = HTTPStatus.BAD_REQUEST):
        super().__init__(message)
        self.status = int(status)


@dataclass(frozen=True)
class Response:
    body: bytes
    content_type: str = "application/json"
    status: int = HTTPStatus.OK
    headers: tuple[tuple[str, str], ...] = ()

    @classmethod
    def json(cls, value, status: int = HTTPStatus.OK) -> Response:
        return cls(json.dumps(value, allow_nan=False).encode("utf-8"), "application/json", status)


@dataclass(frozen=True)
class Request:
    path: str
    query: dict[str, list[str]]
    body: object  # the parsed JSON body, or None


Handler = Callable[[Request], Response]


def page_file(name: str) -> Response:
    """One of the files shipped in this package (calibration.html, stream.js, ...)."""
    data = resources.files("siwnet.web").joinpath(name).read_bytes()
    return Response(data, CONTENT_TYPES[name[name.rfind(".") :]])


def _favicon() -> bytes:
    """A 32x32 PNG of a green road quadrilateral; browsers ask for /favicon.ico by themselves."""
    icon = np.zeros((32, 32, 4), np.uint8)
    cv2.fillConvexPoly(icon, np.array([[11, 6], [21, 6], [30, 28], [2, 28]], np.int32), (40, 200, 40, 255), cv2.LINE_AA)
    return cv2.imencode(".png", icon)[1].tobytes()


FAVICON = Response(_favicon(), "image/png")


class PageServer(ThreadingHTTPServer):
    """Serves `routes` ({(method, path): handler}) on host:port until shutdown()."""

    daemon_threads = True  # a browser that keeps a connection open never holds up the end of the run
    allow_reuse_address = True

    def __init__(self, host: str, port: int, routes: dict[tuple[str, str], Handler], access: PageAccess | None = None):
        """access: the token every request must carry; required on any address but loopback."""
        self.routes = {("GET", "/favicon.ico"): lambda request: FAVICON, **routes}
        self.loopback = _is_loopback(host)
        if not self.loopback and access is None:
            raise ValueError(f"{host}: a page off loopback serves only with a token")
        self.access = access
        if ":" in host:
            self.address_family = socket.AF_INET6
        super().__init__((host, port), _RequestHandler)
        self._thread: threading.Thread | None = None

    def handle_error(self, request, client_address) -> None:
        """A connection that fails outside a handler (reset while its request was read) is
        dropped quietly: socketserver would print a traceback among the records' summary."""
        error = sys.exc_info()[1]
        if not isinstance(error, ConnectionError):
            print(
                f"page server: a request from {client_address[0]} failed ({type(error).__name__}: {error})",
                file=sys.stderr,
            )

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{'[' + host + ']' if ':' in host else host}:{port}/"

    def start(self) -> PageServer:
        """Serve on a background thread (daemon: it never keeps the process alive)."""
        self._thread = threading.Thread(
            target=self.serve_forever, kwargs={"poll_interval": 0.2}, name="page-server", daemon=True
        )
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._thread is not None:
            self.shutdown()
            self._thread.join(timeout=2.0)
        self.server_close()


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")


def _host_name(header: str) -> str:
    """The host of a Host header, without its port: "127.0.0.1:8765" -> "127.0.0.1", "[::1]:80" -> "::1"."""
    if header.startswith("["):
        return header[1 : header.find("]")] if "]" in header else header
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


class _RequestHandler(BaseHTTPRequestHandler):
    server: PageServer
    protocol_version = "HTTP/1.1"

    def do_GET(self):
        self._answer("GET")

    def do_PUT(self):
        self._answer("PUT")

    def do_POST(self):
        self._answer("POST")

    def _answer(self, method: str) -> None:
        try:
            response = self._respond(method)
        except WebRequestError as error:
            response = Response.json({"error": str(error)}, error.status)
        except Exception as error:  # a handler's bug must not kill the server or show a traceback
            response = Response.json(
                {"error": f"the server could not answer ({type(error).__name__}: {error})"},
                HTTPStatus.INTERNAL_SERVER_ERROR,
            )
        if response.status in (HTTPStatus.REQUEST_ENTITY_TOO_LARGE, HTTPStatus.UNAUTHORIZED):
            self.close_connection = True  # its body was never read
        try:
            self.send_response(response.status)
            self.send_header("Content-Type", response.content_type)
            self.send_header("Content-Length", str(len(response.body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            for name, value in response.headers:
                self.send_header(name, value)
            self.end_headers()
            self.wfile.write(response.body)
        except ConnectionError:  # the page was closed or reloaded mid-answer: nobody is left to tell
            self.close_connection = True

    def _respond(self, method: str) -> Response:
        if self.server.loopback:
            host = _host_name(self.headers.get("Host") or "")
            if host not in LOOPBACK_NAMES:
                raise WebRequestError(f"Host {host!r}: this page answers only as localhost", HTTPStatus.FORBIDDEN)
        parts = urlsplit(self.path)
        if self.server.access is not None:
            refused = self._refused(method, parts.path, parse_qs(parts.query))
            if refused is not None:
                return refused
        handler = self.server.routes.get((method, parts.path))
        if handler is None:
            if any(path == parts.path for _, path in self.server.routes):
                raise WebRequestError(f"{method} is not allowed on {parts.path}", HTTPStatus.METHOD_NOT_ALLOWED)
            raise WebRequestError(f"no such page: {parts.path}", HTTPStatus.NOT_FOUND)
        return handler(Request(parts.path, parse_qs(parts.query), self._body(method)))

    def _refused(self, method: str, path: str, query: dict[str, list[str]]) -> Response | None:
        """The answer to a request without the token (401) or to the one-time login link; None: go on."""
        access = self.server.access
        assert access is not None
        if method == "GET" and path == LOGIN_PATH:
            cookie = access.login((query.get("code") or [""])[0])
            if cookie is not None:
                return Response(
                    b"",
                    "text/plain",
                    HTTPStatus.SEE_OTHER,
                    (("Location", "/"), ("Set-Cookie", cookie), ("Referrer-Policy", "no-referrer")),
                )
        elif access.allows(self.headers.get("Authorization"), self.headers.get("Cookie")):
            return None
        message = (
            "this link was used already or is not the current one: use the newest link the command printed"
            if path == LOGIN_PATH
            else "this page needs its token: open the link the command printed, or send Authorization: Bearer TOKEN"
        )
        return Response(
            json.dumps({"error": message}).encode("utf-8"),
            "application/json",
            HTTPStatus.UNAUTHORIZED,
            (("WWW-Authenticate", 'Bearer realm="siwnet"'),),
        )

    def _body(self, method: str):
        length_text = self.headers.get("Content-Length") or "0"
        if not re.fullmatch(r"[0-9]{1,15}", length_text):  # ASCII digits only: int() takes "٣" and "1_0"
            raise WebRequestError("Content-Length: expected a number of bytes")
        length = int(length_text)
        if length > MAX_BODY_BYTES:
            raise WebRequestError(
                f"request body of {length} bytes; expected at most {MAX_BODY_BYTES}",
                HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
            )
        data = self.rfile.read(length) if length else b""
        if method == "GET":
            return None
        if (self.headers.get("Content-Type") or "").split(";")[0].strip() != "application/json":
            raise WebRequestError(
                "expected a JSON body (Content-Type: application/json)", HTTPStatus.UNSUPPORTED_MEDIA_TYPE
            )
        try:
            return json.loads(data.decode("utf-8")) if data else None
        except (UnicodeDecodeError, ValueError):
            raise WebRequestError("the body is not valid JSON") from None
        except RecursionError:  # json's decoder recurses once per level of nesting
            raise WebRequestError("the body's JSON is nested too deeply; the API's bodies are flat objects") from None

    def log_message(self, format, *args):  # stdout carries records, stderr the summary: no access log
        pass
