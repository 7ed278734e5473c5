"""The wheel tracks on rendered pictures: `siwnet-infer --render` (plain and baked models) and the
render code draw each strip where the camera file's geometry puts it (projected in the test, see
conftest.StripPixels), its edges on the BEV inset, and each track's friction as a mark on the
gauge; a camera file without tracks gets no strips."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from siwnet.batch.render import render_frame
from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.infer import main as infer
from siwnet.models import DEFAULT_MODEL, TRACKS_MODEL
from siwnet.runtime.estimate import Estimate

TRACKS = ("left", "right")


def estimate_with_tracks(left=0.3, right=0.8):
    tracks = {
        "left": Estimate(left, 0.05, left - 0.08, left + 0.08, float("nan")),
        "right": Estimate(right, 0.05, right - 0.08, right + 0.08, float("nan")),
    }
    return Estimate(0.55, 0.1, 0.4, 0.7, 0.49, tracks)


@pytest.mark.parametrize("reduction", [1, 2])
def test_strips_lie_on_the_projected_strip_edges_and_nowhere_else(strip_pixels, reduction):
    calibration = load_calibration(DEFAULT_CAMERA)
    where = strip_pixels(calibration)
    # A flat grey frame (as decoded at full or half size): nothing in it has a track's colour.
    frame = np.full((calibration.image_height // reduction, calibration.image_width // reduction, 3), 90, np.uint8)
    picture = render_frame(frame, np.full((324, 324, 3), 90, np.uint8), estimate_with_tracks(), calibration, 0.9)
    for name in TRACKS:
        assert where.share_on_edges(picture, name) == 1.0, name
        # Six pixels off the edge, either side: road, not strip (a strip shifted or scaled would be there).
        assert where.share_on_edges(picture, name, offset=6, radius=1) == 0.0, name
        assert where.share_on_edges(picture, name, offset=-6, radius=1) == 0.0, name
        for column in where.columns[name]:
            assert where.inset_share(picture, name, column) == 1.0, (name, column)
        middle = sum(where.columns[name]) / 2
        assert where.inset_share(picture, name, middle) == 0.0
    # Every pixel of a track's colour in the frame is on its outline or in its label above the near end.
    view = picture[: where.view_height].astype(int)
    for name in TRACKS:
        ys, xs = np.nonzero(np.abs(view - where.COLOURS[name]).max(axis=2) < 60)
        outline = where.corners[name].astype(np.float32).reshape(-1, 1, 2)
        inset_left = where.WIDTH - where.INSET_SIDE - 10
        near_x, near_y = (where.corners[name][2] + where.corners[name][3]) / 2
        on = [
            abs(cv2.pointPolygonTest(outline, (float(x), float(y)), True)) <= 3
            or (abs(x - near_x) < 90 and near_y - 40 < y < near_y)
            or (x >= inset_left - 2 and y <= 10 + where.INSET_SIDE + 2)
            for x, y in zip(xs, ys)
        ]
        assert len(on) > 500 and all(on), name


def test_the_gauge_marks_each_tracks_friction(strip_pixels):
    calibration = load_calibration(DEFAULT_CAMERA)
    where = strip_pixels(calibration)
    frame = np.full((calibration.image_height, calibration.image_width, 3), 90, np.uint8)
    bev = np.full((324, 324, 3), 90, np.uint8)
    picture = render_frame(frame, bev, estimate_with_tracks(0.3, 0.8), calibration, 0.9)
    assert abs(where.marker_x(picture, "left") - where.gauge_x(0.3)) <= 1
    assert abs(where.marker_x(picture, "right") - where.gauge_x(0.8)) <= 1
    # A whole-ROI model with a camera that has tracks: the strips, but no marks (no numbers to show).
    plain = render_frame(frame, bev, Estimate(0.55, 0.1, 0.4, 0.7, 0.49), calibration, 0.9)
    assert where.share_on_edges(plain, "left") == 1.0
    assert where.marker_x(plain, "left") is None and where.marker_x(plain, "right") is None


def test_a_camera_without_tracks_gets_no_strips(strip_pixels):
    calibration = load_calibration(DEFAULT_CAMERA)
    where = strip_pixels(calibration)
    calibration.wheel_tracks = None  # and so no track numbers either (runtime/track_outputs.py)
    frame = np.full((calibration.image_height, calibration.image_width, 3), 90, np.uint8)
    estimate = Estimate(0.55, 0.1, 0.4, 0.7, 0.49)
    picture = render_frame(frame, np.full((324, 324, 3), 90, np.uint8), estimate, calibration, 0.9)
    for name, colour in where.COLOURS.items():
        assert where.share_on_edges(picture, name) == 0.0
        assert not (np.abs(picture.astype(int) - colour).max(axis=2) < 60).any()


def rendered(tmp_path, model, *extra):
    """siwnet-infer on the first example frame with --render, as a user runs it: (picture, CSV row)."""
    inputs = tmp_path / "frames"
    inputs.mkdir(exist_ok=True)
    frame = sorted((DEFAULT_CAMERA.parents[1] / "examples" / "frames").glob("*.jpg"))[0]
    (inputs / frame.name).write_bytes(frame.read_bytes())
    output, renders = tmp_path / f"{model.stem}.csv", tmp_path / f"renders-{model.stem}"
    assert infer([str(inputs), "--model", str(model), *extra, "-o", str(output), "--render", str(renders), "-q"]) == 0
    (picture,) = renders.iterdir()
    with open(output, newline="") as file:
        (row,) = csv.DictReader(file)
    return cv2.imread(str(picture)), row


def check_render(picture, row, strip_pixels, with_numbers: bool):
    where = strip_pixels(load_calibration(DEFAULT_CAMERA))
    for name in TRACKS:
        # A JPEG of a real road: most, not all, points along each edge keep the colour; beside them, few.
        assert where.share_on_edges(picture, name, tolerance=80) >= 0.9, name
        assert where.share_on_edges(picture, name, offset=8, radius=1, tolerance=80) <= 0.1, name
        for column in where.columns[name]:
            assert where.inset_share(picture, name, column, tolerance=100) >= 0.8, (name, column)
        mark = where.marker_x(picture, name, tolerance=80)
        if with_numbers:
            assert abs(mark - where.gauge_x(float(row[f"friction_{name}"]))) <= 2, name
        else:
            assert mark is None


@pytest.mark.slow
def test_infer_render_draws_the_tracks_with_the_models_numbers(tmp_path, strip_pixels):
    picture, row = rendered(tmp_path, TRACKS_MODEL, "--calib", str(DEFAULT_CAMERA))
    assert row["status"] == "ok" and row["friction_left"] != row["friction_right"]
    check_render(picture, row, strip_pixels, with_numbers=True)
    picture, row = rendered(tmp_path, DEFAULT_MODEL, "--calib", str(DEFAULT_CAMERA))
    check_render(picture, row, strip_pixels, with_numbers=False)  # the camera's tracks, no numbers


@pytest.mark.slow
def test_a_baked_tracks_model_renders_its_own_cameras_tracks(tmp_path, strip_pixels):
    pytest.importorskip("onnx")  # siwnet bake needs it (the [bake] extra)
    from siwnet.commands.bake import main as bake

    baked = tmp_path / "baked-tracks.onnx"
    assert bake([str(TRACKS_MODEL), "--calib", str(DEFAULT_CAMERA), "-o", str(baked)]) == 0
    picture, row = rendered(tmp_path, baked)  # no --calib: the model's own calibration and tracks
    assert row["friction_left"] != ""
    check_render(picture, row, strip_pixels, with_numbers=True)
