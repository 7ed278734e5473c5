"""Make docs/calibrate_web.png and docs/stream_web.png: both pages in Chromium, through Playwright.

    python docs/make_web_screenshots.py [--seconds 45]

The calibration page runs `siwnet calibrate web` on the first example frame with the bundled
camera (its wheel tracks shown), one corner dragged; the stream page runs `siwnet-stream --model
models/siwnet-demo-tracks.onnx --rate 4 --http` (a gauge per wheel track) on
the example frames served as a 10 fps MJPEG camera (benchmarks/mjpeg_server.py), each frame
for 3 s as if the road changed every 3 s, for --seconds, shown with a one-minute plot. Needs
the [dev] extra (playwright) and Debian's chromium at /usr/bin/chromium.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

from mjpeg_server import MjpegServer  # noqa: E402

SIWNET = str(Path(sys.executable).with_name("siwnet"))
VIEWPORT = {"width": 1360, "height": 800}


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def calibration_page(browser, frame: Path, output: Path) -> None:
    with tempfile.TemporaryDirectory() as folder:
        process = subprocess.Popen(
            [
                SIWNET,
                "calibrate",
                "web",
                str(frame),
                "--calib",
                str(REPO / "cameras" / "seeingthroughfog_stereo_left.yaml"),
                "-o",
                "cam.yaml",
                "--port",
                "0",
            ],
            stdout=subprocess.PIPE,
            text=True,
            cwd=folder,
        )
        try:
            url = process.stdout.readline().split()[3]
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url)
            page.wait_for_selector('circle[data-corner="BL"]')
            handle = page.locator('circle[data-corner="BL"]').bounding_box()
            page.mouse.move(handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2)
            page.mouse.down()
            page.mouse.move(handle["x"] + 30, handle["y"] + handle["height"] / 2, steps=5)
            page.mouse.up()
            page.wait_for_function("!sending && document.getElementById('bev').complete")
            page.wait_for_timeout(300)
            page.screenshot(path=str(output), full_page=True)
        finally:
            process.send_signal(2)
            process.wait(10)


def stream_page(browser, seconds: float, output: Path) -> None:
    frames = [p.read_bytes() for p in sorted((REPO / "examples" / "frames").glob("*.jpg")) for _ in range(30)]
    port = free_port()
    with MjpegServer(frames, fps=10) as camera, tempfile.TemporaryDirectory() as folder:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "siwnet.commands.stream",
                camera.url,
                "--model",
                str(REPO / "models" / "siwnet-demo-tracks.onnx"),
                "--rate",
                "4",
                "-o",
                f"{folder}/records.jsonl",
                "--http",
                f"127.0.0.1:{port}",
                "--quiet",
            ]
        )
        try:
            time.sleep(seconds)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(f"http://127.0.0.1:{port}/?minutes=1")
            page.wait_for_function("document.getElementById('frame').naturalWidth > 0", timeout=30000)
            page.wait_for_timeout(1500)
            # A frame repeated for 3 s reads as a frozen camera (stale): show the page on an estimate.
            page.wait_for_function("document.getElementById('status').textContent === 'ok'", timeout=30000)
            page.wait_for_timeout(500)
            page.screenshot(path=str(output), full_page=True)
        finally:
            process.terminate()
            process.wait(30)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=45.0, help="how long the stream runs before the picture")
    args = parser.parse_args()
    frame = sorted((REPO / "examples" / "frames").glob("*.jpg"))[0].resolve()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
        calibration_page(browser, frame, REPO / "docs" / "calibrate_web.png")
        stream_page(browser, args.seconds, REPO / "docs" / "stream_web.png")
        browser.close()
    print("wrote docs/calibrate_web.png and docs/stream_web.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
