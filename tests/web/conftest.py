"""Fixtures for the pages: HTTP calls, the calibration page as a process, and a real Chromium."""

from __future__ import annotations

import importlib.util
import json
import shutil
import socket
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
SIWNET = str(Path(sys.executable).with_name("siwnet"))  # the console script of this environment


class Http:
    """JSON calls against one server: (status, parsed body or raw bytes)."""

    def __init__(self, url: str):
        self.url = url.rstrip("/")

    def call(self, method: str, path: str, body=None, headers=None):
        raw = isinstance(body, bytes)
        data = body if raw or body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url + path, data=data, method=method, headers=headers or {})
        if body is not None and not raw:
            request.add_header("Content-Type", "application/json")
        try:
            with urllib.request.urlopen(request, timeout=30) as response:
                status, content_type, payload = response.status, response.headers["Content-Type"], response.read()
        except urllib.error.HTTPError as error:
            status, content_type, payload = error.code, error.headers["Content-Type"], error.read()
        return status, json.loads(payload) if content_type == "application/json" else payload

    def get(self, path, **kwargs):
        return self.call("GET", path, **kwargs)

    def put(self, path, body, **kwargs):
        return self.call("PUT", path, body, **kwargs)

    def post(self, path, body=None, **kwargs):
        return self.call("POST", path, body if body is not None else {}, **kwargs)


@pytest.fixture(scope="session")
def example_frame(repo_root) -> Path:
    return sorted((repo_root / "examples" / "frames").glob("*.jpg"))[0]


@pytest.fixture(scope="session")
def mjpeg_camera(repo_root):
    """mjpeg_camera(fps) -> an MjpegServer (benchmarks/mjpeg_server.py) sending the example frames in a loop."""
    spec = importlib.util.spec_from_file_location("mjpeg_server", repo_root / "benchmarks" / "mjpeg_server.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    frames = [path.read_bytes() for path in sorted((repo_root / "examples" / "frames").glob("*.jpg"))]
    return lambda fps: module.MjpegServer(frames, fps=fps)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="session")
def free_port():
    """free_port() -> a port nothing listens on now, on 127.0.0.1."""
    return _free_port


@pytest.fixture(scope="session")
def http_client():
    """http_client(url) -> an Http: JSON calls against one server."""
    return Http


@pytest.fixture(scope="session")
def siwnet_command() -> str:
    """The `siwnet` console script of this environment."""
    return SIWNET


@pytest.fixture
def calibrate_web(tmp_path):
    """calibrate_web(*arguments) -> (Http, process): `siwnet calibrate web ... --port 0`, stopped with SIGINT
    at teardown."""
    processes = []

    def start(*arguments):
        process = subprocess.Popen(
            [SIWNET, "calibrate", "web", *map(str, arguments), "--port", "0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        processes.append(process)
        line = process.stdout.readline()
        assert line.startswith("calibration page on http://127.0.0.1:"), (line, process.stderr.read())
        return Http(line.split()[3]), process

    yield start
    for process in processes:
        if process.poll() is None:
            process.send_signal(2)
            process.wait(10)


@pytest.fixture(scope="session")
def chromium():
    """A Playwright Chromium (Debian's /usr/bin/chromium; `playwright install` cannot download here).
    Playwright comes with the [dev] extra; only the browser may be missing, and then the tests skip."""
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.is_file() or shutil.which(str(CHROMIUM)) is None:
        pytest.skip(f"{CHROMIUM} is absent: install Debian's chromium (apt-get install chromium) for the browser tests")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        yield browser
        browser.close()


@pytest.fixture
def page(chromium):
    """A fresh page; every console error and page error it shows is in page.errors (checked by the tests)."""
    context = chromium.new_context(viewport={"width": 1400, "height": 900})
    page = context.new_page()
    page.errors = []
    page.on("console", lambda message: message.type == "error" and page.errors.append(message.text))
    page.on("pageerror", lambda error: page.errors.append(str(error)))
    yield page
    context.close()
