"""`siwnet calibrate points|ground|check|preview` end to end."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from siwnet.calibration import geometry
from siwnet.calibration.ground_drawing import draw_ground_frame, road_texture
from siwnet.calibration.preview import ROI_BGR
from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.calibrate import main as calibrate

DESIGN_CORNERS = np.array([[719, 675], [1257, 675], [1713, 958], [263, 958]], dtype=float)


def run_one_line_error(argv, capsys) -> str:
    """Run the command, expect exit 2 with exactly one line on stderr; return that line."""
    assert calibrate(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    return lines[0]


@st.composite
def convex_quads(draw):
    """TL, TR, BR, BL of a convex quadrilateral in a 1920x1024 image, on a 1/16 px grid
    (exact in float32, which cv2.getPerspectiveTransform takes)."""
    centre = np.array([draw(st.floats(500, 1420)), draw(st.floats(350, 674))])
    jitter = np.array([draw(st.floats(-35, 35)) for _ in range(4)])
    radius = np.array([draw(st.floats(80, 340)) for _ in range(4)])
    angles = np.radians(np.array([225.0, 315.0, 45.0, 135.0]) + jitter)
    points = np.round((centre + np.stack([radius * np.cos(angles), radius * np.sin(angles)], 1)) * 16) / 16
    edges = np.roll(points, -1, 0) - points
    lengths = np.linalg.norm(edges, axis=1)
    turns = edges[:, 0] * np.roll(edges, -1, 0)[:, 1] - edges[:, 1] * np.roll(edges, -1, 0)[:, 0]
    assume(np.all(turns > 0.05 * lengths * np.roll(lengths, -1)))
    return points


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(points=convex_quads(), bev=st.sampled_from([(324, 324), (256, 192), (100, 300)]))
@pytest.mark.slow
def test_points_stores_the_perspective_transform_of_opencv(points, bev):
    with tempfile.TemporaryDirectory() as folder:
        output = Path(folder) / "cam.yaml"
        argv = [
            "points",
            "--image-size",
            "1920x1024",
            "--bev-size",
            f"{bev[0]}x{bev[1]}",
            "-o",
            str(output),
            "--points",
        ]
        argv += [f"{float(x)!r},{float(y)!r}" for x, y in points]
        assert calibrate(argv) == 0
        stored = load_calibration(output).bev_from_image
    corners = geometry.bev_corner_points(bev)
    expected = cv2.getPerspectiveTransform(points.astype(np.float32), corners.astype(np.float32))
    # Equal up to scale: compare after fixing the bottom-right entry to 1.
    assert np.allclose(stored / stored[2, 2], expected / expected[2, 2], rtol=1e-7, atol=1e-9)
    # Round trip BEV -> image -> BEV within a micro-pixel.
    grid = np.stack(np.meshgrid(np.linspace(0, bev[0] - 1, 9), np.linspace(0, bev[1] - 1, 9)), -1).reshape(-1, 2)
    back = geometry.apply_homography(stored, geometry.apply_homography(np.linalg.inv(stored), grid))
    assert np.abs(back - grid).max() < 1e-6


def test_ground_with_the_seeingthroughfog_numbers_lands_on_the_design_corners(tmp_path, camera_info_path):
    output = tmp_path / "cam.yaml"
    argv = [
        "ground",
        "--intrinsics",
        str(camera_info_path),
        "--height",
        "1.24",
        "--near",
        "6.5",
        "--far",
        "17.5",
        "--left",
        "2.0",
        "--right",
        "2.0",
        "-o",
        str(output),
    ]
    assert calibrate(argv) == 0
    calibration = load_calibration(output)
    assert np.abs(calibration.roi_image_points - DESIGN_CORNERS).max() < 2.0
    assert calibration.ground_roi_m == {"near": 6.5, "far": 17.5, "left": 2.0, "right": 2.0}


@pytest.mark.parametrize(
    "option, axis, direction",
    [("--pitch-deg", 1, -1), ("--yaw-deg", 0, +1)],
    ids=["pitch down moves the ROI up", "yaw left moves the ROI right"],
)
def test_ground_mount_angles_move_the_corners(tmp_path, camera_info_path, option, axis, direction):
    corners = {}
    for angle in ("0", "1.5"):
        output = tmp_path / f"{angle}.yaml"
        assert (
            calibrate(
                ["ground", "--intrinsics", str(camera_info_path), "--height", "1.24", option, angle, "-o", str(output)]
            )
            == 0
        )
        corners[angle] = load_calibration(output).roi_image_points
    assert np.all(direction * (corners["1.5"][:, axis] - corners["0"][:, axis]) > 10)


def test_ground_roll_lowering_the_right_side_raises_the_right_of_the_road(tmp_path, camera_info_path):
    flat, rolled = tmp_path / "flat.yaml", tmp_path / "rolled.yaml"
    assert calibrate(["ground", "--intrinsics", str(camera_info_path), "--height", "1.24", "-o", str(flat)]) == 0
    assert (
        calibrate(
            ["ground", "--intrinsics", str(camera_info_path), "--height", "1.24", "--roll-deg", "1", "-o", str(rolled)]
        )
        == 0
    )
    before, after = load_calibration(flat).roi_image_points, load_calibration(rolled).roi_image_points
    assert after[2, 1] < before[2, 1] - 5  # near-right corner rises
    assert after[3, 1] > before[3, 1] + 5  # near-left corner drops


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--far", "100"], "reaches the horizon"),
        (["--left", "10"], "outside the 1920x1024 image"),
        (["--pitch-deg", "-40"], "outside the 1920x1024 image"),
        (["--yaw-deg", "80"], "behind the camera"),
        (["--near", "9", "--far", "8"], "0 < near < far"),
        (["--height", "0"], "camera height 0"),
        (["--height", "inf"], "expected a finite number"),
        (["--left", "nan"], "expected a finite number"),
    ],
)
def test_ground_refuses_unusable_rois(tmp_path, camera_info_path, capsys, extra, expected):
    output = tmp_path / "cam.yaml"
    argv = ["ground", "--intrinsics", str(camera_info_path), "--height", "1.24", "-o", str(output)] + extra
    assert expected in run_one_line_error(argv, capsys)
    assert not output.exists()


def test_ground_refuses_a_bad_intrinsics_file(tmp_path, capsys):
    bad = tmp_path / "info.yaml"
    bad.write_text("image_width: 1920\nimage_height: 1024\n")
    line = run_one_line_error(
        ["ground", "--intrinsics", str(bad), "--height", "1.2", "-o", str(tmp_path / "o.yaml")], capsys
    )
    assert str(bad) in line and "camera_matrix: missing" in line


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["points", "--image-size", "1920by1024", "--points", "1,1", "2,1", "2,2", "1,2"], "WIDTHxHEIGHT"),
        (["points", "--image-size", "1920x1024", "--points", "1,1", "2,1", "2;2", "1,2"], "is not a point"),
        (["points", "--image-size", "1920x1024", "--points", "1,1", "2,1", "2,2"], "expected 4 arguments"),
        (
            ["points", "--image-size", "640x480", "--points", "100,100", "500,100", "700,400", "50,400"],
            "outside the 640x480",
        ),
        (
            ["points", "--image-size", "640x480", "--points", "100,100", "500,100", "50,400", "600,400"],
            "self-intersecting",
        ),
        (["check"], "calibration"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_code_2(tmp_path, capsys, argv, expected):
    if argv[0] == "points":
        argv = argv + ["-o", str(tmp_path / "out.yaml")]
    assert expected in run_one_line_error(argv, capsys)


def test_points_does_not_replace_an_existing_file_without_force(tmp_path, capsys):
    output = tmp_path / "cam.yaml"
    output.write_text("precious\n")
    argv = [
        "points",
        "--image-size",
        "640x480",
        "--points",
        "200,200",
        "440,200",
        "620,470",
        "20,470",
        "-o",
        str(output),
    ]
    assert "--force" in run_one_line_error(argv, capsys)
    assert output.read_text() == "precious\n"
    assert calibrate(argv + ["--force"]) == 0
    assert load_calibration(output).image_size == (640, 480)


def test_no_subcommand_prints_help_and_exits_2(capsys):
    assert calibrate([]) == 2
    assert "points" in capsys.readouterr().out


@pytest.fixture(scope="module")
def frame_path(tmp_path_factory) -> Path:
    """A synthetic 1920x1024 road frame of the bundled camera, as PNG."""
    calibration = load_calibration(DEFAULT_CAMERA)
    image_from_ground = geometry.image_from_ground(calibration.camera_matrix, 1.24)
    frame = draw_ground_frame(
        calibration.image_size, image_from_ground, road_texture(seed=4, x_far=60.0), supersample=1
    )
    path = tmp_path_factory.mktemp("frames") / "frame.png"
    cv2.imwrite(str(path), frame)
    return path


def test_check_prints_the_summary_and_accepts_a_matching_frame(capsys, frame_path):
    assert calibrate(["check", str(DEFAULT_CAMERA), "--frame", str(frame_path)]) == 0
    out = capsys.readouterr().out
    assert "1920x1024" in out and "bev: 324x324" in out
    assert "TL (718.9, 675.0)" in out and "BL (263.3, 957.5)" in out
    assert "roi area: 280803 px^2" in out
    assert "near edge 4.49 across" in out and "far edge 1.67 across" in out
    # The far edge of the paper's ROI is magnified in depth: the summary warns.
    assert "warning: the far edge is upsampled" in out
    assert "matches the calibration" in out


def test_check_refuses_a_frame_of_another_size(tmp_path, capsys):
    frame = tmp_path / "small.png"
    cv2.imwrite(str(frame), np.zeros((720, 1280, 3), np.uint8))
    line = run_one_line_error(["check", str(DEFAULT_CAMERA), "--frame", str(frame)], capsys)
    assert "1280x720" in line and "1920x1024" in line


def test_check_refuses_a_frame_that_is_not_an_image(tmp_path, capsys):
    frame = tmp_path / "notes.png"
    frame.write_text("not an image")
    line = run_one_line_error(["check", str(DEFAULT_CAMERA), "--frame", str(frame)], capsys)
    assert str(frame) in line and "not an image of a supported format" in line


def test_preview_draws_the_roi_and_puts_the_bev_beside_the_frame(tmp_path, frame_path):
    output = tmp_path / "preview.png"
    assert calibrate(["preview", str(DEFAULT_CAMERA), str(frame_path), "-o", str(output)]) == 0
    picture = cv2.imread(str(output))
    frame = cv2.imread(str(frame_path))
    # Frame (1920) + gap + BEV scaled to the frame's height (1024).
    assert picture.shape[0] == 1024 and 1920 + 1024 <= picture.shape[1] <= 1920 + 1024 + 20
    # The ROI outline is drawn: ROI-green pixels on the edge from BL to BR, none far off it.
    roi_green = np.all(np.abs(picture[:, :1920].astype(int) - ROI_BGR) < 40, axis=2)
    assert roi_green[950:966, 300:1700].sum() > 1000
    assert roi_green[100:400].sum() == 0
    # Outside the drawing the frame is untouched.
    assert np.array_equal(picture[300:400, 100:1800], frame[300:400, 100:1800])
    # The right panel is the BEV, enlarged.
    bev = BevWarp(load_calibration(DEFAULT_CAMERA)).warp(frame)
    panel = picture[:, -1024:]
    # Between the wheel tracks' strips (columns 79-119 and 204-244), which are drawn on it.
    middle = cv2.resize(panel, (324, 324), interpolation=cv2.INTER_AREA)[120:200, 130:195]
    assert np.abs(middle.astype(int) - bev[120:200, 130:195]).mean() < 4


def test_preview_width_option_and_bad_output(tmp_path, capsys, frame_path):
    output = tmp_path / "small.png"
    assert calibrate(["preview", str(DEFAULT_CAMERA), str(frame_path), "-o", str(output), "--width", "800"]) == 0
    assert cv2.imread(str(output)).shape[1] == 800
    capsys.readouterr()
    line = run_one_line_error(["preview", str(DEFAULT_CAMERA), str(frame_path), "-o", str(tmp_path / "p.gif")], capsys)
    assert ".png or .jpg" in line


def test_dispatcher_gives_one_line_for_argparse_errors():
    # Through `siwnet` itself, in a fresh interpreter: argparse must not print its usage block.
    result = subprocess.run(
        [sys.executable, "-m", "siwnet", "calibrate", "points", "--image-size", "big"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert len(result.stderr.splitlines()) == 1 and "WIDTHxHEIGHT" in result.stderr
    assert "Traceback" not in result.stderr


POINTS_640 = ["--image-size", "640x480", "--points", "200,200", "440,200", "620,470", "20,470"]


def test_force_replaces_a_file_but_never_a_fifo_or_device(tmp_path, capsys):
    fifo = tmp_path / "cam.yaml"
    os.mkfifo(fifo)
    line = run_one_line_error(["points", *POINTS_640, "-o", str(fifo), "--force"], capsys)
    assert "FIFO" in line and "not a regular file" in line
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and os.listdir(tmp_path) == ["cam.yaml"]
    device = tmp_path / "null.yaml"
    try:
        os.mknod(device, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except OSError:
        pytest.skip("cannot make a device node here")
    assert "character device" in run_one_line_error(["points", *POINTS_640, "-o", str(device), "--force"], capsys)
    assert stat.S_ISCHR(os.stat(device).st_mode)


def test_check_prints_control_characters_of_the_camera_name_escaped(tmp_path, capsys):
    output = tmp_path / "cam.yaml"
    name = "front\x1b[2J\rfake: ok\n\udcff"
    assert calibrate(["points", *POINTS_640, "--camera-name", name, "-o", str(output)]) == 0
    assert load_calibration(output).camera_name == name  # the file keeps the name as given
    capsys.readouterr()
    assert calibrate(["check", str(output)]) == 0
    out = capsys.readouterr().out
    assert "camera: front\\x1b[2J\\x0dfake: ok\\x0a\\xff, 640x480" in out and "\x1b" not in out and "\r" not in out


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--image-size", "20000x100", "--points", "100,10", "300,10", "400,90", "10,90"], "sides from 1 to 16384"),
        ([*POINTS_640, "--bev-size", "5000x5000"], "sides from 2 to 4096"),
    ],
)
def test_points_refuses_what_check_would_refuse_and_writes_nothing(tmp_path, capsys, argv, expected):
    assert expected in run_one_line_error(["points", *argv, "-o", str(tmp_path / "cam.yaml")], capsys)
    assert os.listdir(tmp_path) == []


def test_a_calibration_that_would_not_read_back_is_not_written(tmp_path):
    from siwnet.calibration.calibration import CalibrationError
    from siwnet.calibration.create import calibration_from_points
    from siwnet.calibration.writing import save_calibration

    wide = calibration_from_points((20000, 100), [[100, 10], [300, 10], [400, 90], [10, 90]])
    large_bev = calibration_from_points((640, 480), [[200, 200], [440, 200], [620, 470], [20, 470]], (5000, 5000))
    for calibration, expected in ((wide, "image_width: 20000"), (large_bev, "bev_size: \\[5000, 5000\\]")):
        with pytest.raises(CalibrationError, match=expected) as refused:
            save_calibration(calibration, tmp_path / "cam.yaml")
        assert "not written" in str(refused.value)
    assert os.listdir(tmp_path) == []
