"""The calibration page shows the camera's wheel tracks: /api/calibration gives each strip's outline
where the camera file's geometry puts it (projected in the test, conftest.StripPixels), the page draws
it there on the frame and its columns on the BEV, both follow a new ground ROI, and a camera file
without tracks shows none. `siwnet calibrate preview` draws the strips on the frame the same way."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.calibrate import main as calibrate

TRACKS = ("left", "right")


def outline_corners(outline):
    """TL, TR, BR, BL of a strip outline as the API gives it: down the first column, up the last."""
    points = np.array(outline)
    half = len(points) // 2
    return np.array([points[0], points[-1], points[half], points[half - 1]])


def assert_api_tracks_are_projected(state, calibration, strip_pixels):
    where = strip_pixels(calibration, width=calibration.image_width)
    assert state["tracks"]["track_width_m"] == calibration.wheel_tracks.track_width_m
    for name in TRACKS:
        strip = state["tracks"]["strips"][name]
        assert np.abs(outline_corners(strip["frame_outline"]) - where.corners[name]).max() < 0.01, name
        assert np.abs(np.array(strip["bev_columns"]) - where.columns[name]).max() < 0.001


def screenshot(page, selector):
    return cv2.imdecode(np.frombuffer(page.locator(selector).screenshot(), np.uint8), cv2.IMREAD_COLOR)


def assert_page_draws_them(page, calibration, strip_pixels):
    shot = screenshot(page, "#frame")  # the frame with the overlay's strokes over it
    where = strip_pixels(calibration, width=shot.shape[1])
    bev = screenshot(page, ".bev-box")
    for name in TRACKS:
        assert where.share_on_edges(shot, name, tolerance=40) == 1.0, name
        assert where.share_on_edges(shot, name, offset=8, radius=1, tolerance=40) == 0.0, name
        for column in where.columns[name]:
            x = (column + 0.5) * bev.shape[1] / calibration.bev_size[0]
            assert where.near(bev, (x, bev.shape[0] * 0.6), name, radius=1, tolerance=40), (name, column)
        middle = (sum(where.columns[name]) / 2 + 0.5) * bev.shape[1] / calibration.bev_size[0]
        assert not where.near(bev, (middle, bev.shape[0] * 0.6), name, radius=1, tolerance=40)


def test_the_api_gives_each_strip_where_the_geometry_puts_it(calibrate_web, example_frame, tmp_path, strip_pixels):
    out = tmp_path / "cam.yaml"
    http, _ = calibrate_web(example_frame, "--calib", DEFAULT_CAMERA, "-o", out)
    status, state = http.get("/api/calibration")
    assert status == 200 and state["problem"] is None
    assert_api_tracks_are_projected(state, load_calibration(DEFAULT_CAMERA), strip_pixels)
    # A wider ground ROI: the strips are metres on the ground, so they move in the frame and in the BEV.
    status, moved = http.put("/api/ground", {"left": 2.5})
    assert status == 200 and moved["tracks"]["strips"] != state["tracks"]["strips"]
    assert http.post("/api/save")[0] == 200
    assert_api_tracks_are_projected(moved, load_calibration(out), strip_pixels)


def test_a_camera_file_without_tracks_has_none(calibrate_web, example_frame, tmp_path):
    camera = tmp_path / "no_tracks.yaml"
    camera.write_text(
        "\n".join(line for line in DEFAULT_CAMERA.read_text().splitlines() if "wheel_tracks" not in line) + "\n"
    )
    http, _ = calibrate_web(example_frame, "--calib", camera, "-o", tmp_path / "cam.yaml")
    assert http.get("/api/calibration")[1]["tracks"] is None


@pytest.mark.slow
def test_the_page_draws_the_strips_on_the_frame_and_the_bev(calibrate_web, page, example_frame, tmp_path, strip_pixels):
    out = tmp_path / "cam.yaml"
    http, _ = calibrate_web(example_frame, "--calib", DEFAULT_CAMERA, "-o", out)
    page.goto(http.url)
    page.wait_for_selector("polygon.track.left")
    page.wait_for_function("document.getElementById('bev').complete && document.getElementById('frame').complete")
    assert_page_draws_them(page, load_calibration(DEFAULT_CAMERA), strip_pixels)
    assert page.locator("#tracks").inner_text() == "wheel tracks 1.55 m apart, strips 0.5 m wide"
    page.fill('#ground input[name="left"]', "2.5")
    page.click("#ground button")
    page.wait_for_function("state.ground.left === 2.5")
    page.click("#save")
    page.wait_for_function("document.getElementById('save-result').textContent.startsWith('wrote')")
    page.wait_for_function("document.getElementById('bev').complete")
    assert_page_draws_them(page, load_calibration(out), strip_pixels)  # where the saved file puts them now
    assert page.errors == []


@pytest.mark.slow
def test_a_page_without_tracks_draws_none(calibrate_web, page, example_frame, tmp_path):
    camera = tmp_path / "no_tracks.yaml"
    camera.write_text(
        "\n".join(line for line in DEFAULT_CAMERA.read_text().splitlines() if "wheel_tracks" not in line) + "\n"
    )
    http, _ = calibrate_web(example_frame, "--calib", camera, "-o", tmp_path / "cam.yaml")
    page.goto(http.url)
    page.wait_for_selector("circle[data-corner='BL']")
    assert page.locator(".track").count() == 0 and page.locator("#tracks").is_hidden()
    assert page.errors == []


def test_preview_draws_the_strips_on_the_frame_where_the_geometry_puts_them(tmp_path, repo_root, strip_pixels):
    frame_path = min((repo_root / "examples" / "frames").glob("*.jpg"))
    output = tmp_path / "preview.png"
    assert calibrate(["preview", str(DEFAULT_CAMERA), str(frame_path), "-o", str(output)]) == 0
    picture = cv2.imread(str(output))
    calibration = load_calibration(DEFAULT_CAMERA)
    where = strip_pixels(calibration, width=calibration.image_width)  # the frame at full size, on the left
    for name in TRACKS:
        assert where.share_on_edges(picture, name, tolerance=40) == 1.0, name
        assert where.share_on_edges(picture, name, offset=8, radius=1, tolerance=40) == 0.0, name
