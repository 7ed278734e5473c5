"""`siwnet calibrate web`'s JSON API without a browser: corners and ground geometry in, the
BEV, the check figures, refusals and the saved file out, checked against the calibration package."""

from __future__ import annotations

import socket
import struct
import subprocess

import cv2
import numpy as np
import pytest

from siwnet.calibration.create import calibration_from_points
from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.calibration_summary import summary
from siwnet.runtime.frames import decode_frame
from siwnet.web.calibration_editor import CalibrationEditor
from siwnet.web.calibration_server import calibration_server

CORNERS = [[700.5, 670.25], [1270.0, 672.0], [1700.0, 950.0], [280.0, 955.5]]


@pytest.fixture
def editor_server(example_frame, tmp_path, http_client):
    """An editor of the bundled camera's calibration on the first example frame, served on a free port."""
    frame = decode_frame(example_frame.read_bytes())
    editor = CalibrationEditor(frame, tmp_path / "cam.yaml", calibration=load_calibration(DEFAULT_CAMERA))
    server = calibration_server(editor, "127.0.0.1", 0).start()
    yield http_client(server.url), editor, frame
    server.stop()


def bev_of(png: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)


@pytest.mark.slow
def test_the_page_saves_the_dragged_corners_and_check_accepts_exactly_them(
    calibrate_web, example_frame, camera_info_path, tmp_path, siwnet_command
):
    out = tmp_path / "cam.yaml"
    http, process = calibrate_web(example_frame, "--intrinsics", camera_info_path, "-o", out)
    status, state = http.get("/api/calibration")
    assert status == 200 and state["has_intrinsics"] and state["problem"] is None
    status, state = http.put("/api/roi", {"points": CORNERS})
    assert status == 200 and state["points"] == CORNERS and state["problem"] is None
    status, state = http.post("/api/save")
    assert status == 200 and state["saved"] == str(out)
    check = subprocess.run(
        [siwnet_command, "calibrate", "check", str(out), "--frame", str(example_frame)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert check.returncode == 0, check.stderr
    assert "TL (700.5, 670.2)  TR (1270.0, 672.0)  BR (1700.0, 950.0)  BL (280.0, 955.5)" in check.stdout
    saved = load_calibration(out)
    assert saved.roi_image_points.tolist() == CORNERS
    assert saved.camera_matrix is not None and saved.camera_name == "stereo_left"  # the intrinsics are kept
    # A second save of this page's own file replaces it; the page stops on SIGINT with exit 0.
    assert http.put("/api/roi", {"points": [[x + 5, y] for x, y in CORNERS]})[0] == 200
    assert http.post("/api/save")[0] == 200
    assert load_calibration(out).roi_image_points[0, 0] == 705.5
    process.send_signal(2)
    assert process.wait(10) == 0


def test_the_bev_is_bevwarps_and_changes_with_the_corners(editor_server):
    http, editor, frame = editor_server
    status, png = http.get("/api/bev.png")
    before = bev_of(png)
    assert status == 200 and np.array_equal(before, BevWarp(editor.calibration).warp(frame))
    http.put("/api/roi", {"points": CORNERS})
    after = bev_of(http.get("/api/bev.png")[1])
    expected = BevWarp(calibration_from_points((1920, 1024), np.array(CORNERS))).warp(frame)
    assert np.array_equal(after, expected) and np.abs(after.astype(int) - before).mean() > 2


def test_the_check_figures_are_those_of_calibrate_check(editor_server):
    http, editor, _ = editor_server
    state = http.get("/api/calibration")[1]
    check = state["check"]
    text = summary(editor.calibration)
    s = check["sampling"]
    assert (
        f"near edge {s['near_across']:.2f} across, {s['near_in_depth']:.2f} in depth; "
        f"far edge {s['far_across']:.2f} across, {s['far_in_depth']:.2f} in depth"
    ) in text
    assert f"anti-aliased warp: {check['antialias_subsamples'][0]}x{check['antialias_subsamples'][1]}" in text
    assert check["warnings"] and all(
        f"warning: {w}" in text for w in check["warnings"]
    )  # the paper's far edge is upsampled
    assert state["mode"] == "ground" and state["ground"]["height_m"] == 1.24


@pytest.mark.parametrize(
    "points,message",
    [
        ([[719, 675], [1257, 675], [263, 958], [1713, 958]], "self-intersecting"),
        ([[700, 700], [900, 700], [1100, 700], [300, 900]], "degenerate"),
        ([[719, 675], [1257, 675], [2100, 958], [263, 958]], "outside the 1920x1024 image"),
        ([[719, 675], [263, 958], [1713, 958], [1257, 675]], "anticlockwise"),
    ],
)
def test_an_invalid_roi_is_refused_with_its_message_and_nothing_is_saved(editor_server, points, message):
    http, editor, _ = editor_server
    good = http.get("/api/calibration")[1]["points"]
    status, answer = http.put("/api/roi", {"points": points})
    assert status == 400 and message in answer["error"] and "\n" not in answer["error"]
    state = http.get("/api/calibration")[1]
    assert state["problem"] == answer["error"] and state["points"] == good  # the last valid ROI stays
    status, answer = http.post("/api/save")
    assert status == 409 and message in answer["error"] and not editor.output.exists()


@pytest.mark.parametrize(
    "body,message",
    [
        ({}, 'expected {"points"'),
        ({"points": [[1, 2], [3, 4]]}, "four [x, y]"),
        ({"points": [[1, 2], [3, 4], [5, 6], ["a", 8]]}, "four [x, y]"),
        ({"points": [[1, 2], [3, 4], [5, 6], [True, 8]]}, "four [x, y]"),
        ({"points": "719,675"}, "four [x, y]"),
        ([1, 2], 'expected {"points"'),
    ],
)
def test_malformed_roi_bodies_get_a_400_with_the_expected_form(editor_server, body, message):
    http, _, _ = editor_server
    status, answer = http.put("/api/roi", body)
    assert status == 400 and message in answer["error"]


def test_ground_geometry_gives_the_papers_corners_and_refuses_the_horizon(editor_server):
    http, _, _ = editor_server
    status, state = http.put("/api/ground", {"height_m": 1.24, "near": 6.5, "far": 17.5, "left": 2, "right": 2})
    assert status == 200 and state["mode"] == "ground"
    assert np.allclose(state["points"], [[718.9, 675.0], [1257.4, 675.0], [1713.0, 957.5], [263.3, 957.5]], atol=0.06)
    status, answer = http.put("/api/ground", {"far": 80})
    assert status == 400 and "horizon" in answer["error"]
    status, answer = http.put("/api/ground", {"near": "six"})
    assert status == 400 and answer["error"].startswith("near: 'six'")
    status, answer = http.put("/api/ground", {"height": 1.2})
    assert status == 400 and "unknown field 'height'" in answer["error"]


def test_ground_geometry_needs_intrinsics(example_frame, tmp_path, http_client):
    frame = decode_frame(example_frame.read_bytes())
    server = calibration_server(CalibrationEditor(frame, tmp_path / "cam.yaml"), "127.0.0.1", 0).start()
    try:
        http = http_client(server.url)
        status, state = http.get("/api/calibration")
        assert status == 200 and not state["has_intrinsics"] and state["problem"] is None  # a starting ROI
        status, answer = http.put("/api/ground", {"height_m": 1.24})
        assert status == 400 and "intrinsics" in answer["error"]
    finally:
        server.stop()


def test_a_file_made_since_the_start_is_not_replaced(editor_server):
    http, editor, _ = editor_server
    editor.output.write_text("someone else's\n")
    status, answer = http.post("/api/save")
    assert status == 409 and "exists" in answer["error"]
    assert editor.output.read_text() == "someone else's\n"


def test_requests_from_elsewhere_and_without_json_are_refused(editor_server):
    http, _, _ = editor_server
    status, answer = http.get("/api/calibration", headers={"Host": "attacker.example:8765"})
    assert status == 403 and "localhost" in answer["error"]
    assert http.get("/api/calibration", headers={"Host": "localhost:8765"})[0] == 200
    status, answer = http.call("PUT", "/api/roi", b"", headers={"Content-Type": "text/plain"})
    assert status == 415
    status, answer = http.get("/api/nothing")
    assert status == 404 and "no such page" in answer["error"]
    assert http.call("POST", "/api/calibration", {})[0] == 405
    status, icon = http.get("/favicon.ico")
    assert status == 200 and icon.startswith(b"\x89PNG")


@pytest.mark.slow
def test_the_command_refuses_at_start(calibrate_web, example_frame, camera_info_path, tmp_path, siwnet_command):
    existing = tmp_path / "cam.yaml"
    existing.write_text("keep\n")

    def refused(*arguments) -> str:
        done = subprocess.run(
            [siwnet_command, "calibrate", "web", *map(str, arguments)], capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
        return done.stderr

    assert "exists; pass --force" in refused(example_frame, "-o", existing)
    assert "expected -o OUT.yaml" in refused(example_frame)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 200, 3), np.uint8))
    assert "200x100" in refused(small, "--calib", DEFAULT_CAMERA, "-o", tmp_path / "new.yaml")
    assert "--calib" in refused(
        example_frame, "--calib", DEFAULT_CAMERA, "--intrinsics", camera_info_path, "-o", tmp_path / "new.yaml"
    )
    http, _ = calibrate_web(example_frame, "-o", tmp_path / "first.yaml")
    port = http.url.rsplit(":", 1)[1]
    assert "cannot listen on 127.0.0.1:" in refused(example_frame, "-o", tmp_path / "new.yaml", "--port", port)
    assert existing.read_text() == "keep\n"


@pytest.mark.slow
def test_a_client_that_goes_away_mid_answer_leaves_no_traceback(editor_server, capfd):
    http, _, _ = editor_server
    host, port = http.url.removeprefix("http://").split(":")
    for _ in range(20):
        client = socket.create_connection((host, int(port)))
        client.sendall(f"GET /api/bev.png HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
        client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))  # close with a reset
        client.close()
    assert http.get("/api/calibration")[0] == 200
    assert capfd.readouterr().err == ""


def test_a_file_put_at_out_after_the_first_save_is_never_replaced(calibrate_web, example_frame, tmp_path):
    """Before: once the page had saved, any file at OUT was replaced (200); now only the file the page wrote."""
    out = tmp_path / "cam.yaml"
    http, _ = calibrate_web(example_frame, "-o", out)
    assert http.post("/api/save")[0] == 200
    own = out.read_bytes()
    out.write_text("another program's file\n")  # in place: same inode, another size and time
    status, answer = http.post("/api/save")
    assert status == 409 and "changed by another program since this page saved it" in answer["error"]
    assert out.read_text() == "another program's file\n"
    replaced = tmp_path / "other.yaml"
    replaced.write_bytes(own)  # a copy of the page's own file, renamed over it: same bytes, another inode
    replaced.rename(out)
    assert http.post("/api/save")[0] == 409 and out.read_bytes() == own
    out.unlink()  # nothing at OUT: nothing to lose, the page saves again, and may replace its own file
    assert http.post("/api/save")[0] == 200
    assert http.put("/api/roi", {"points": CORNERS})[0] == 200
    assert http.post("/api/save")[0] == 200 and load_calibration(out).roi_image_points.tolist() == CORNERS


def test_with_force_only_the_file_there_at_the_start_is_replaced(calibrate_web, example_frame, tmp_path):
    out = tmp_path / "cam.yaml"
    out.write_text("the old file\n")
    http, _ = calibrate_web(example_frame, "-o", out, "--force")
    out.write_text("written while the page was open\n")
    status, answer = http.post("/api/save")
    assert status == 409 and "since this page started" in answer["error"]
    assert out.read_text() == "written while the page was open\n"


HUGE = int("9" * 400)


@pytest.mark.parametrize(
    "path,body,message",
    [
        ("/api/roi", {"points": [[HUGE, 675], [1257, 675], [1713, 958], [263, 958]]}, "[0][0]: an integer too large"),
        ("/api/roi", {"points": [["719", 675], [1257, 675], [1713, 958], [263, 958]]}, "[0][0]: '719' is a string"),
        ("/api/roi", {"points": [[719, 675], [1257, 675], [1713, 958], [263, None]]}, "[3][1]: None is not a number"),
        ("/api/ground", {"height_m": HUGE}, "height_m: an integer too large"),
        ("/api/ground", {"height_m": "1.24"}, "height_m: '1.24' is a string"),
        ("/api/ground", {"height_m": 1.24, "near": "6.5"}, "near: '6.5' is a string"),
    ],
)
def test_numbers_out_of_range_or_sent_as_strings_are_a_400(
    calibrate_web, example_frame, camera_info_path, tmp_path, path, body, message
):
    """Before: the 400-digit integer was a 500 (OverflowError) and "719" was taken as a number (200)."""
    http, _ = calibrate_web(example_frame, "--intrinsics", camera_info_path, "-o", tmp_path / "cam.yaml")
    before = http.get("/api/calibration")[1]
    status, answer = http.put(path, body)
    assert status == 400 and message in answer["error"] and "\n" not in answer["error"], answer
    after = http.get("/api/calibration")[1]
    assert after["points"] == before["points"]


def test_bodies_nested_too_deeply_or_with_odd_lengths_are_a_400(calibrate_web, example_frame, tmp_path):
    """Before: JSON nested 20,000 deep was a 500 (RecursionError)."""
    http, _ = calibrate_web(example_frame, "-o", tmp_path / "cam.yaml")
    deep = b"[" * 20000 + b"]" * 20000
    status, answer = http.call("PUT", "/api/roi", deep, headers={"Content-Type": "application/json"})
    assert status == 400 and "nested too deeply" in answer["error"]
    host, port = http.url.removeprefix("http://").split(":")
    for length in ("1_0", "9" * 5000):  # int() takes "1_0"; 5000 digits are beyond what int() parses
        with socket.create_connection((host, int(port))) as client:
            client.sendall(
                f"PUT /api/roi HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
                f"Content-Length: {length}\r\n\r\n{{}}".encode()
            )
            assert client.recv(4096).split(b"\r\n", 1)[0].endswith(b"400 Bad Request"), length
    assert http.get("/api/calibration")[0] == 200


def test_a_save_keeps_the_files_wheel_tracks_for_the_new_roi(editor_server):
    http, editor, _ = editor_server
    tracks = load_calibration(DEFAULT_CAMERA).wheel_tracks
    assert tracks is not None  # the bundled camera carries wheel tracks
    # Ground geometry: the tracks are metres on the ground, placed on the new ground ROI.
    assert http.put("/api/ground", {"height_m": 1.24, "left": 2.5, "right": 2.5})[0] == 200
    assert http.post("/api/save")[0] == 200
    saved = load_calibration(editor.output)
    assert saved.wheel_tracks == tracks and saved.ground_roi_m["left"] == 2.5
    # Dragged corners: no ground geometry, so the ROI's width comes from the last ground ROI.
    assert http.put("/api/roi", {"points": CORNERS})[0] == 200
    assert http.post("/api/save")[0] == 200
    saved = load_calibration(editor.output)
    assert saved.ground_roi_m is None and saved.wheel_tracks is not None
    assert (saved.wheel_tracks.track_width_m, saved.wheel_tracks.strip_width_m, saved.wheel_tracks.roi_width_m) == (
        tracks.track_width_m,
        tracks.strip_width_m,
        5.0,
    )
    # A ground ROI narrower than the tracks is the page's problem, and nothing is saved.
    status, answer = http.put("/api/ground", {"height_m": 1.24, "left": 0.5, "right": 0.5})
    assert status == 400 and "wheel_tracks" in answer["error"]
    assert http.post("/api/save")[0] == 409
