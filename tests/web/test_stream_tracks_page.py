"""The stream page's wheel tracks: in a real Chromium, siwnet-stream --http with the tracks model on a
live MJPEG camera shows a gauge per track beside the whole road's, with the numbers the API and the
record file report for the record shown, and the page's status text and colour; /api/frame.jpg draws
the strips where the camera file's geometry puts them, with the newest record's track numbers."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pytest

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import TRACKS_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.session import SessionSettings
from siwnet.stream.health import HealthPolicy
from siwnet.stream.loop import StreamOptions, run_stream
from siwnet.stream.sources import open_source
from siwnet.web.stream_server import stream_server
from siwnet.web.stream_watch import StreamWatch

COMMAND = [sys.executable, "-m", "siwnet.commands.stream"]

# Everything the gauges show, read in one go so that a record arriving meanwhile cannot mix two.
SHOWN = """() => {
  const text = (id) => document.getElementById(id).textContent;
  const shown = {seq: Number(document.querySelector('#numbers td.number').textContent)};
  for (const track of ['left', 'right']) {
    const status = document.getElementById(`status-${track}`);
    shown[track] = {
      hidden: document.getElementById(`gauge-${track}`).classList.contains('hidden'),
      friction: text(`friction-${track}`), interval: text(`interval-${track}`), status: status.textContent,
      colour: getComputedStyle(status).backgroundColor,
      point: document.querySelector(`#gauge-${track} .point`).style.left,
    };
  }
  shown.status = text('status');
  shown.colour = getComputedStyle(document.getElementById('status')).backgroundColor;
  return shown;
}"""


@pytest.mark.slow
def test_the_page_shows_a_gauge_per_wheel_track_with_the_apis_numbers(
    mjpeg_camera, page, tmp_path, http_client, free_port
):
    out = tmp_path / "records.jsonl"
    port = free_port()
    with mjpeg_camera(10) as camera:
        process = subprocess.Popen(
            [
                *COMMAND,
                camera.url,
                "--model",
                str(TRACKS_MODEL),
                "--calib",
                str(DEFAULT_CAMERA),
                "--rate",
                "4",
                "--threads",
                "1",
                "-o",
                str(out),
                "--http",
                f"127.0.0.1:{port}",
                "--duration",
                "60",
            ],
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert "live page on http://127.0.0.1:" in process.stderr.readline()
            http = http_client(f"http://127.0.0.1:{port}/")
            page.goto(http.url)
            page.wait_for_function(
                "!document.getElementById('gauge-left').classList.contains('hidden') && "
                "['ok', 'late'].includes(document.getElementById('status-left').textContent)",
                timeout=40000,
            )
            first = page.evaluate(SHOWN)["seq"]
            page.wait_for_function(
                f"Number(document.querySelector('#numbers td.number').textContent) > {first + 1}", timeout=30000
            )
            shown = page.evaluate(SHOWN)
            status, latest = http.get("/api/latest")
            assert status == 200 and latest["seq"] >= shown["seq"]
            reported = http.get(f"/api/history?after={shown['seq'] - 1}")[1]["records"][0]  # the API's record shown
            assert {"friction_left", "upper_right"} <= set(latest) and latest["friction_left"] is not None
            assert page.locator("#roi-title").inner_text() == "whole road"
        finally:
            process.send_signal(15)
            assert process.wait(30) == 0
    records = {r["seq"]: r for r in map(json.loads, out.read_text().splitlines())}
    record = records[shown["seq"]]
    assert {key: value for key, value in reported.items() if key != "t"} == record  # the API reports the JSON line
    assert record["status"] in ("ok", "late") and shown["status"] == record["status"]
    for track in ("left", "right"):
        gauge = shown[track]
        assert not gauge["hidden"]
        # The JSON line's numbers, as the whole road's gauge shows its own (two decimals).
        assert gauge["friction"] == f"{record[f'friction_{track}']:.2f}"
        assert gauge["interval"] == f"90% [{record[f'lower_{track}']:.2f}, {record[f'upper_{track}']:.2f}]"
        # The page's state text and colour, the same as the header's.
        assert gauge["status"] == record["status"] and gauge["colour"] == shown["colour"]
        # The bar's mark sits at the track's friction on the 0..1 range.
        assert abs(float(gauge["point"].rstrip("%")) - 100 * record[f"friction_{track}"]) < 0.01
    # Two tracks, two numbers (the tracks model reads the example frames' tracks differently).
    assert any(r["friction_left"] != r["friction_right"] for r in records.values() if r["friction_left"] is not None)
    assert page.errors == []


class Lines:
    def __init__(self):
        self.records = []

    def send(self, record):
        self.records.append(json.loads(record.json_line()))

    def close(self):
        pass


def test_the_pages_frame_draws_the_strips_with_the_newest_records_numbers(mjpeg_camera, http_client, strip_pixels):
    estimator = FrictionEstimator(TRACKS_MODEL, DEFAULT_CAMERA, settings=SessionSettings(intra_op_threads=1))
    watch, lines, stop = StreamWatch(estimator), Lines(), threading.Event()
    server = stream_server(watch, "127.0.0.1", 0).start()
    http = http_client(server.url)
    try:
        with mjpeg_camera(20) as camera:
            options = StreamOptions(rate_hz=10, policy=HealthPolicy(5.0, 2.0))
            thread = threading.Thread(
                target=run_stream, args=(estimator, open_source(camera.url), [lines], options, stop, watch)
            )
            thread.start()
            deadline = time.monotonic() + 60
            while len(lines.records) < 3:
                assert time.monotonic() < deadline and thread.is_alive()
                time.sleep(0.05)
            stop.set()
            thread.join(20)
        status, jpeg = http.get("/api/frame.jpg")
    finally:
        server.stop()
    assert status == 200
    picture = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    newest = lines.records[-1]
    assert newest["status"] in ("ok", "late")
    where = strip_pixels(estimator.calibration)
    for name in ("left", "right"):
        assert where.share_on_edges(picture, name, tolerance=80) >= 0.9, name
        assert where.share_on_edges(picture, name, offset=8, radius=1, tolerance=80) <= 0.1, name
        # The mark on the gauge is the newest record's friction of that track.
        assert abs(where.marker_x(picture, name, tolerance=80) - where.gauge_x(newest[f"friction_{name}"])) <= 2
