"""siwnet-stream's page API without a browser: /api/latest is the newest JSON line, /api/history
the records, /api/frame.jpg the runtime's render of the newest estimated frame, drawn only when asked."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest

from siwnet.batch.render import render_frame
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import DEFAULT_INT8_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.session import SessionSettings
from siwnet.stream.health import HealthPolicy
from siwnet.stream.loop import StreamOptions, run_stream
from siwnet.stream.sources import open_source
from siwnet.web.stream_server import stream_server
from siwnet.web.stream_watch import StreamWatch


class Lines:
    def __init__(self):
        self.records = []

    def send(self, record):
        self.records.append(json.loads(record.json_line()))

    def close(self):
        pass


@pytest.fixture(scope="module")
def estimator():
    return FrictionEstimator(DEFAULT_INT8_MODEL, DEFAULT_CAMERA, settings=SessionSettings(intra_op_threads=1))


def test_latest_history_and_the_frame_match_the_json_lines(mjpeg_camera, estimator, repo_root, http_client):
    watch, lines, stop = StreamWatch(estimator), Lines(), threading.Event()
    server = stream_server(watch, "127.0.0.1", 0).start()
    http = http_client(server.url)
    try:
        assert http.get("/api/latest")[0] == 503 and http.get("/api/frame.jpg")[0] == 404
        with mjpeg_camera(20) as camera:
            source = open_source(camera.url)
            thread = threading.Thread(
                target=run_stream,
                args=(
                    estimator,
                    source,
                    [lines],
                    StreamOptions(rate_hz=10, policy=HealthPolicy(5.0, 2.0)),
                    stop,
                    watch,
                ),
            )
            thread.start()
            deadline = time.monotonic() + 60
            while len(lines.records) < 6:
                assert time.monotonic() < deadline and thread.is_alive()
                time.sleep(0.05)
            assert watch.renders == 0  # nobody asked: nothing drawn
            stop.set()
            thread.join(20)
        latest = http.get("/api/latest")
        assert latest == (200, lines.records[-1])
        history = http.get("/api/history?after=-1")[1]
        assert [{k: v for k, v in r.items() if k != "t"} for r in history["records"]] == lines.records
        assert history["interval_level"] == 0.9 and history["estimated_seq"] == lines.records[-1]["seq"]
        assert (
            http.get(f"/api/history?after={lines.records[2]['seq']}")[1]["records"][0]["seq"] == lines.records[3]["seq"]
        )
        assert http.get("/api/history?after=x")[0] == 400

        status, jpeg = http.get("/api/frame.jpg")
        shown = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        newest = lines.records[-1]
        path = sorted((repo_root / "examples" / "frames").glob("*.jpg"))[newest["frame"] % 8]
        frame = estimator.decode(path.read_bytes())
        expected = render_frame(frame, estimator.warp(frame), estimator.estimate(frame), estimator.calibration, 0.9)
        assert status == 200 and shown.shape == expected.shape == (683 + 120, 1280, 3)
        assert np.abs(shown.astype(int) - expected).mean() < 2.0  # JPEG's loss only
        assert http.get("/api/frame.jpg")[1] == jpeg and watch.renders == 1  # drawn once per frame
    finally:
        server.stop()


@pytest.mark.slow
def test_the_http_address_is_checked_at_start(repo_root, free_port, tmp_path):
    command = [
        sys.executable,
        "-m",
        "siwnet.commands.stream",
        str(repo_root / "examples" / "frames"),
        "--int8",
        "--duration",
        "1",
    ]
    token = tmp_path / "token"
    token.write_text("0123456789abcdef0123\n")  # an address off loopback needs one (test_page_token.py)
    for address, message, extra in (
        ("nonsense", "expected HOST:PORT", []),
        ("127.0.0.1:0", "expected HOST:PORT", []),
        ("no.such.host.invalid:8080", "cannot listen there", ["--token-file", str(token)]),
    ):
        done = subprocess.run([*command, "--http", address, *extra], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
        assert message in done.stderr and done.stderr.startswith("siwnet-stream: --http")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", free_port()))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run([*command, "--http", f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "cannot listen there" in done.stderr and done.stderr.count("\n") == 1


@pytest.mark.slow
def test_a_client_fetching_the_frame_in_a_loop_gets_at_most_the_render_limit(repo_root, free_port):
    """Before: each request for a new record drew a new picture (one per record, the model's CPU);
    now at most 2.5 pictures are drawn and answered a second (docs/stream.md)."""
    import importlib.util
    import tempfile

    spec = importlib.util.spec_from_file_location("mjpeg_server", repo_root / "benchmarks" / "mjpeg_server.py")
    mjpeg_server = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mjpeg_server)
    # Every frame differs (a counter in the sky), so every picture drawn differs from the others.
    first = cv2.imread(str(min((repo_root / "examples" / "frames").glob("*.jpg"))))
    frames = []
    for number in range(300):
        frame = first.copy()
        cv2.putText(frame, str(number), (40, 120), cv2.FONT_HERSHEY_SIMPLEX, 4, (255, 255, 255), 8)
        frames.append(cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
    port = free_port()
    with mjpeg_server.MjpegServer(frames, fps=30) as camera, tempfile.TemporaryDirectory() as folder:
        out = f"{folder}/records.jsonl"
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "siwnet.commands.stream",
                camera.url,
                "--int8",
                "--threads",
                "1",
                "--http",
                f"127.0.0.1:{port}",
                "-o",
                out,
                "--quiet",
            ],
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            import urllib.error
            import urllib.request

            def fetch() -> bytes | None:
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/frame.jpg", timeout=10) as answer:
                        return answer.read()
                except OSError:
                    return None

            deadline = time.monotonic() + 90
            while fetch() is None:
                assert time.monotonic() < deadline and process.poll() is None, process.stderr.read()
                time.sleep(0.1)
            records_before, pictures, requests = _count_lines(out), set(), 0
            start = time.monotonic()
            while time.monotonic() - start < 3.0:
                jpeg = fetch()
                requests += 1
                assert jpeg is not None and jpeg.startswith(b"\xff\xd8")
                pictures.add(jpeg)
            seconds = time.monotonic() - start
            records = _count_lines(out) - records_before
            assert len(pictures) <= 2.5 * seconds + 2, (len(pictures), records, requests, seconds)
            assert requests <= 2.5 * seconds + 2  # answered at the limit's pace: the client's loop is slowed too
            assert len(pictures) >= seconds  # and it still gets new pictures as the stream goes on
            assert records > len(pictures), (records, len(pictures))  # newer records came than were drawn
            for after, status in (("--5", 400), ("9" * 5000, 400), ("-1", 200)):  # before: "--5" was a 500
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/history?after={after}") as answer:
                        assert answer.status == status
                except urllib.error.HTTPError as error:
                    assert error.code == status and "expected a record number" in error.read().decode()
        finally:
            process.send_signal(2)
            process.wait(30)


def _count_lines(path: str) -> int:
    try:
        with open(path, "rb") as file:
            return file.read().count(b"\n")
    except FileNotFoundError:
        return 0
