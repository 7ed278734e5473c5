"""The stream page's wheel-track gauges in a real Chromium: siwnet-stream --http with the tracks model
on a live MJPEG camera shows a gauge per track beside the whole road's, with the numbers the API
and the record file report for the record shown, and the page's status text and colour."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import TRACKS_MODEL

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
            assert {"friction_left", "upper_right"} <= set(latest) and latest["friction_left"] is not None
            assert page.locator("#roi-title").inner_text() == "whole road"
        finally:
            process.send_signal(15)
            assert process.wait(30) == 0
    records = {r["seq"]: r for r in map(json.loads, out.read_text().splitlines())}
    record = records[shown["seq"]]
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
