"""The calibration page in a real Chromium (Playwright): drag a corner, the BEV changes, save,
and `siwnet calibrate check` accepts the file with exactly those corners; an invalid ROI shows
its message and saves nothing; no console errors."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA

REFUSAL_LOGGED = "the server responded with a status of 400"  # Chromium logs each refused PUT as an error


def drag_corner(page, name: str, frame_xy) -> None:
    """Press on the corner's handle and release it over frame pixel frame_xy, in several moves."""
    handle = page.locator(f'circle[data-corner="{name}"]').bounding_box()
    box = page.locator("#overlay").bounding_box()
    x = box["x"] + frame_xy[0] * box["width"] / 1920
    y = box["y"] + frame_xy[1] * box["height"] / 1024
    page.mouse.move(handle["x"] + handle["width"] / 2, handle["y"] + handle["height"] / 2)
    page.mouse.down()
    page.mouse.move(x, y, steps=8)
    page.mouse.up()


def wait_for_state(http, condition, page):
    page.wait_for_function("() => true")  # yields to the page's requests
    for _ in range(100):
        state = http.get("/api/calibration")[1]
        if condition(state):
            return state
        page.wait_for_timeout(50)
    raise AssertionError(f"the page did not reach the state: {state}")


@pytest.mark.slow
def test_drag_a_corner_the_bev_follows_save_and_check_accepts_it(
    calibrate_web, page, example_frame, tmp_path, siwnet_command
):
    out = tmp_path / "cam.yaml"
    http, _ = calibrate_web(example_frame, "--calib", DEFAULT_CAMERA, "-o", out)
    page.goto(http.url)
    page.wait_for_selector('circle[data-corner="TL"]')
    page.wait_for_function(
        "document.getElementById('bev').complete && document.getElementById('bev').naturalWidth === 324"
    )
    bev_before = page.locator("#bev").screenshot()
    start = http.get("/api/calibration")[1]
    assert (
        page.locator("#figures").inner_text().count("\n") >= 6 and "upsampled" in page.locator("#warnings").inner_text()
    )

    drag_corner(page, "TL", (600, 640))
    state = wait_for_state(
        http,
        lambda s: s["version"] > start["version"] and abs(s["points"][0][0] - 600) < 3 and not page.evaluate("sending"),
        page,
    )
    assert abs(state["points"][0][1] - 640) < 3 and state["points"][1:] == start["points"][1:]
    assert state["mode"] == "points" and state["problem"] is None
    page.wait_for_function(
        f"document.getElementById('bev').src.endsWith('v={state['version']}') && "
        "document.getElementById('bev').complete"
    )
    assert page.locator("#bev").screenshot() != bev_before
    assert f"{state['points'][0][0]:.1f}, {state['points'][0][1]:.1f}" in page.locator("#corners").inner_text()

    page.click("#save")
    page.wait_for_function("document.getElementById('save-result').textContent !== ''")
    assert page.locator("#save-result").inner_text() == f"wrote {out}"
    check = subprocess.run(
        [siwnet_command, "calibrate", "check", str(out), "--frame", str(example_frame)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert check.returncode == 0, check.stderr
    saved = load_calibration(out).roi_image_points
    assert np.array_equal(saved, np.array(state["points"]))  # the corners the page showed, exactly
    assert f"TL ({saved[0][0]:.1f}, {saved[0][1]:.1f})" in check.stdout
    assert page.errors == []


@pytest.mark.slow
def test_an_invalid_roi_shows_its_message_and_saves_nothing(calibrate_web, page, example_frame, tmp_path):
    out = tmp_path / "cam.yaml"
    http, _ = calibrate_web(example_frame, "--calib", DEFAULT_CAMERA, "-o", out)
    page.goto(http.url)
    page.wait_for_selector('circle[data-corner="TL"]')
    drag_corner(page, "TL", (1500, 700))  # past TR: the quadrilateral crosses itself
    page.wait_for_selector("#problem-box:not(.hidden)")
    page.wait_for_function("!sending")
    assert "self-intersecting" in page.locator("#problem").inner_text()
    assert page.locator("#save").is_disabled()
    assert page.locator("polygon.outline.invalid").count() == 1
    assert http.post("/api/save")[0] == 409 and not out.exists()
    unexpected = [e for e in page.errors if REFUSAL_LOGGED not in e and "status of 409" not in e]
    assert unexpected == [] and page.errors  # the refusals themselves were seen

    drag_corner(page, "TL", (700, 675))  # back to a valid ROI: the message goes, Save works
    page.wait_for_selector("#problem-box.hidden", state="attached")
    page.click("#save")
    page.wait_for_function("document.getElementById('save-result').textContent.startsWith('wrote')")
    assert load_calibration(out).roi_image_points.shape == (4, 2)


@pytest.mark.slow
def test_ground_geometry_applied_on_the_page_moves_the_corners(
    calibrate_web, page, example_frame, camera_info_path, tmp_path
):
    http, _ = calibrate_web(example_frame, "--intrinsics", camera_info_path, "-o", tmp_path / "cam.yaml")
    page.goto(http.url)
    page.wait_for_selector("#ground-box:not(.hidden)")
    for name, value in (("height_m", "1.24"), ("near", "6.5"), ("far", "17.5"), ("left", "2"), ("right", "2")):
        page.fill(f'#ground input[name="{name}"]', value)
    page.click("#ground button")
    page.wait_for_function("state.mode === 'ground'")
    assert "TL718.9, 675.0" in page.locator("#corners").inner_text().replace("\t", "").replace("\n", "")
    assert "rectangle on a flat road" in page.locator("#mode").inner_text()
    page.fill('#ground input[name="far"]', "80")  # the far edge at the horizon: refused, shown, nothing moves
    page.click("#ground button")
    page.wait_for_selector("#problem-box:not(.hidden)")
    assert "horizon" in page.locator("#problem").inner_text()
    assert http.get("/api/calibration")[1]["ground"]["far"] == 17.5
    assert [e for e in page.errors if REFUSAL_LOGGED not in e] == []
