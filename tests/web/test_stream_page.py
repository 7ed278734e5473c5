"""The stream page in a real Chromium: siwnet-stream --http on a live MJPEG camera shows the
annotated frame, updates its numbers and plot, and logs no console errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

COMMAND = [sys.executable, "-m", "siwnet.commands.stream"]


@pytest.mark.slow
def test_the_page_shows_the_frame_and_follows_the_records(mjpeg_camera, page, tmp_path, http_client, free_port):
    out = tmp_path / "records.jsonl"
    port = free_port()
    with mjpeg_camera(10) as camera:
        process = subprocess.Popen(
            [
                *COMMAND,
                camera.url,
                "--int8",
                "--rate",
                "4",
                "--threads",
                "1",
                "-o",
                str(out),
                "--http",
                f"127.0.0.1:{port}",
                "--duration",
                "40",
            ],
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert "live page on http://127.0.0.1:" in process.stderr.readline()
            http = http_client(f"http://127.0.0.1:{port}/")
            page.goto(http.url)
            page.wait_for_function("document.getElementById('frame').naturalWidth === 1280", timeout=30000)
            page.wait_for_function(
                "document.getElementById('status').textContent === 'ok' || "
                "document.getElementById('status').textContent === 'late'",
                timeout=30000,
            )
            first = int(page.locator("#numbers td.number").first.inner_text())
            page.wait_for_function(
                f"Number(document.querySelector('#numbers td.number').textContent) > {first + 2}", timeout=30000
            )
            shown_seq = int(page.locator("#numbers td.number").first.inner_text())
            shown_friction = page.locator("#friction").inner_text()
            # A run without wheel tracks: the whole road's gauge alone, titled as before.
            assert page.locator("#gauge-left").is_hidden() and page.locator("#gauge-right").is_hidden()
            assert page.locator("#roi-title").inner_text() == "road"
            assert page.evaluate("records.filter((r) => r.friction !== null).length") >= 3  # points on the plot
            plot = page.locator("#plot").screenshot()
            assert len(plot) > 2000  # the canvas drew lines and a band, not an empty box
            latest = http.get("/api/latest")[1]
            assert latest["seq"] >= shown_seq
        finally:
            process.send_signal(15)
            assert process.wait(30) == 0
    records = {r["seq"]: r for r in map(json.loads, out.read_text().splitlines())}
    assert f"{records[shown_seq]['friction']:.2f}" == shown_friction  # the page shows the JSON line's numbers
    assert page.errors == []
