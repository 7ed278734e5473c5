"""siwnet-infer on a folder that mixes good frames with every kind of bad input."""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import os
import struct
import zlib

import cv2
import numpy as np
import pytest

from siwnet.batch.results import FIELDS
from siwnet.calibration.reading import load_calibration
from siwnet.commands import infer
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.latency import LatencyHistogram

WIDTH, HEIGHT = 480, 288


def raw_mosaic(frame: np.ndarray) -> np.ndarray:
    raw = np.empty(frame.shape[:2], np.uint8)
    raw[0::2, 0::2] = frame[0::2, 0::2, 2] // 2
    raw[0::2, 1::2], raw[1::2, 0::2] = frame[0::2, 1::2, 1], frame[1::2, 0::2, 1]
    raw[1::2, 1::2] = frame[1::2, 1::2, 0] // 2
    return raw


def huge_png_header() -> bytes:
    chunk = b"IHDR" + struct.pack(">IIBBBBB", 200_000, 100_000, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk + struct.pack(">I", zlib.crc32(chunk)) + bytes(100)


# name -> expected status and (for errors) words the reason must contain
EXPECTED = {
    "a_good.jpg": ("ok", None),
    "b_good.jpg": ("ok", None),
    "c_good.png": ("ok", None),
    "d_good.JPEG": ("ok", None),
    "e_grey.png": ("ok", None),
    "f_bgra.png": ("ok", None),
    "g_empty.jpg": ("error", "empty file"),
    "h_truncated.jpg": ("error", "truncated JPEG"),
    "i_corrupt.png": ("error", "corrupt PNG"),
    "j_text.jpg": ("error", "not an image of a supported format"),
    "k_folder.jpg": ("error", "directory"),
    "l_dangling.jpg": ("error", "not found"),
    "m_wrong_size.jpg": ("error", "frame is 640x480 but the calibration is for 480x288"),
    "n_16bit.png": ("error", "16-bit PNG frame: convert it to 8 bits"),
    "o_bayer.png": ("error", "raw Bayer data; demosaic"),
    "p_huge.png": ("error", "refused before decoding"),
}


@pytest.fixture(scope="module")
def mixed_folder(tmp_path_factory, textured_frame):
    folder = tmp_path_factory.mktemp("mixed")
    road_texture = functools.partial(textured_frame, noise=10)  # smooth, compresses like a camera frame
    write = lambda name, image: cv2.imwrite(str(folder / name), image)  # noqa: E731
    write("a_good.jpg", road_texture(1))
    write("b_good.jpg", road_texture(2))
    write("c_good.png", road_texture(3))
    cv2.imencode(".jpg", road_texture(4))[1].tofile(str(folder / "d_good.JPEG"))
    write("e_grey.png", cv2.cvtColor(road_texture(5), cv2.COLOR_BGR2GRAY))
    write("f_bgra.png", np.dstack([road_texture(6), np.full((HEIGHT, WIDTH), 200, np.uint8)]))
    (folder / "g_empty.jpg").write_bytes(b"")
    jpeg = cv2.imencode(".jpg", road_texture(7))[1].tobytes()
    (folder / "h_truncated.jpg").write_bytes(jpeg[: len(jpeg) // 2])
    png = bytearray(cv2.imencode(".png", road_texture(8))[1].tobytes())
    png[200:300] = bytes(100)
    (folder / "i_corrupt.png").write_bytes(bytes(png))
    (folder / "j_text.jpg").write_text("camera log, not a picture\n")
    (folder / "k_folder.jpg").mkdir()
    os.symlink(folder / "moved-away.jpg", folder / "l_dangling.jpg")
    write("m_wrong_size.jpg", road_texture(9, (640, 480)))
    write("n_16bit.png", road_texture(10).astype(np.uint16) * 257)
    write("o_bayer.png", raw_mosaic(road_texture(11)))
    (folder / "p_huge.png").write_bytes(huge_png_header())
    (folder / "notes.txt").write_text("not an input: no image extension\n")
    (folder / "nested").mkdir()
    write("nested/q_deeper.jpg", road_texture(12))
    return folder


def read_csv(path) -> list[dict]:
    with open(path, newline="") as file:
        reader = csv.DictReader(file)
        assert tuple(reader.fieldnames) == FIELDS
        return list(reader)


def test_every_input_gets_one_row_in_sorted_order_with_a_reason(
    mixed_folder, onnx_model_path, small_camera_path, tmp_path
):
    out = tmp_path / "results.csv"
    code = infer.main(
        [str(mixed_folder), "--model", str(onnx_model_path), "--calib", str(small_camera_path), "-o", str(out)]
    )
    assert code == 1  # some inputs failed
    rows = read_csv(out)
    assert [os.path.basename(r["image"]) for r in rows] == sorted(EXPECTED)
    assert [r["image"] for r in rows] == sorted(r["image"] for r in rows)
    for row in rows:
        status, reason = EXPECTED[os.path.basename(row["image"])]
        assert row["status"] == status, row
        if status == "ok":
            assert row["error"] == "" and all(row[k] for k in ("friction", "sigma", "lower", "upper", "grip"))
            assert 0 <= float(row["lower"]) <= float(row["friction"]) <= float(row["upper"]) <= 1
        else:
            assert reason in row["error"], row
            assert all(row[k] == "" for k in ("friction", "sigma", "lower", "upper", "grip"))


def test_good_rows_equal_the_runtime_api(mixed_folder, onnx_model_path, small_camera_path, tmp_path):
    out = tmp_path / "results.jsonl"
    args = [str(mixed_folder), "--model", str(onnx_model_path), "--calib", str(small_camera_path), "-o", str(out)]
    assert infer.main(args + ["--batch", "3", "--workers", "2"]) == 1
    rows = {os.path.basename(r["image"]): r for r in map(json.loads, out.read_text().splitlines())}
    estimator = FrictionEstimator(onnx_model_path, load_calibration(small_camera_path))
    frames = {
        "a_good.jpg": cv2.imread(str(mixed_folder / "a_good.jpg")),
        "c_good.png": cv2.imread(str(mixed_folder / "c_good.png")),
        "e_grey.png": cv2.cvtColor(
            cv2.imread(str(mixed_folder / "e_grey.png"), cv2.IMREAD_GRAYSCALE), cv2.COLOR_GRAY2BGR
        ),
        "f_bgra.png": cv2.imread(str(mixed_folder / "f_bgra.png"), cv2.IMREAD_UNCHANGED)[:, :, :3],
    }
    for name, frame in frames.items():
        expected = estimator.estimate(frame)
        for key in ("friction", "sigma", "lower", "upper", "grip"):
            assert rows[name][key] == pytest.approx(getattr(expected, key), abs=1e-6), (name, key)
    assert rows["g_empty.jpg"]["friction"] is None and rows["g_empty.jpg"]["status"] == "error"
    # Different frames give different results: the rows are not one value repeated.
    assert len({rows[n]["friction"] for n in ("a_good.jpg", "b_good.jpg", "c_good.png")}) == 3


def test_recursive_and_stdout_output(mixed_folder, onnx_model_path, small_camera_path, capsys):
    nested = mixed_folder / "nested"
    code = infer.main(
        [
            str(mixed_folder / "a_good.jpg"),
            str(nested),
            "--model",
            str(onnx_model_path),
            "--calib",
            str(small_camera_path),
        ]
    )
    captured = capsys.readouterr()
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(captured.out)))
    assert [os.path.basename(r["image"]) for r in rows] == ["a_good.jpg", "q_deeper.jpg"]
    assert "2 ok, 0 failed" in captured.err and "frames/s" in captured.err and "median latency" in captured.err
    assert "\r[" not in captured.err  # no progress bar when stderr is not a terminal
    infer.main([str(nested), "--model", str(onnx_model_path), "--calib", str(small_camera_path), "--progress"])
    bar = capsys.readouterr().err
    assert "\r[" + "#" * 30 + "] 1/1" in bar and "0 failed" in bar
    assert infer.main([str(mixed_folder), "--model", str(onnx_model_path), "--calib", str(small_camera_path)]) == 1
    flat = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert (
        infer.main([str(mixed_folder), "-r", "--model", str(onnx_model_path), "--calib", str(small_camera_path)]) == 1
    )
    deep = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(deep) == len(flat) + 1 and any(r["image"].endswith("nested/q_deeper.jpg") for r in deep)


def test_bad_arguments_exit_2_with_one_line(tmp_path, onnx_model_path, small_camera_path, capsys):
    base = ["--model", str(onnx_model_path), "--calib", str(small_camera_path)]
    cases = [
        ([str(tmp_path / "nowhere")], "no such file or folder"),
        ([], "no inputs"),
        ([str(tmp_path)], "no images"),
        ([str(tmp_path), "--resume"], "--resume needs"),
        ([str(tmp_path), "-o", str(tmp_path / "out.xlsx")], "use .csv or .jsonl"),
        ([str(tmp_path), "--batch", "0"], "--batch must be at least 1"),
    ]
    for extra, message in cases:
        assert infer.main(extra + base) == 2, extra
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (extra, err)


def test_render_writes_a_readable_picture_per_good_frame(mixed_folder, onnx_model_path, small_camera_path, tmp_path):
    renders = tmp_path / "renders"
    out = tmp_path / "results.csv"
    infer.main(
        [
            str(mixed_folder),
            "--model",
            str(onnx_model_path),
            "--calib",
            str(small_camera_path),
            "-o",
            str(out),
            "--render",
            str(renders),
        ]
    )
    ok = [r for r in read_csv(out) if r["status"] == "ok"]
    pictures = sorted(renders.iterdir())
    assert len(pictures) == len(ok) == 6
    picture = cv2.imread(str(pictures[0]))
    assert picture.shape == (HEIGHT * 1280 // WIDTH + 120, 1280, 3)
    # The ROI outline is drawn in yellow on the frame; the gauge strip is below the frame.
    yellow = (picture[..., 0] < 80) & (picture[..., 1] > 200) & (picture[..., 2] > 200)
    assert yellow[: HEIGHT * 1280 // WIDTH].sum() > 1000
    gauge = picture[HEIGHT * 1280 // WIDTH :]
    assert gauge.std() > 20  # a scale, an interval and text, not an empty strip


@pytest.mark.slow
def test_closed_stdout_pipe_ends_quietly(mixed_folder, onnx_model_path, small_camera_path):
    """`siwnet-infer dir | head -2`: no traceback when the reader of stdout goes away."""
    import subprocess
    import sys

    code = (
        "import os, sys\n"
        "read_end, write_end = os.pipe()\n"
        "os.close(read_end)\n"  # the reader is gone before the first row
        "os.dup2(write_end, 1)\n"
        "from siwnet.commands import infer\n"
        f"raise SystemExit(infer.main([{str(mixed_folder)!r}, '--model', {str(onnx_model_path)!r}, "
        f"'--calib', {str(small_camera_path)!r}, '-q']))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 141, result.stderr
    assert "Traceback" not in result.stderr


def test_median_latency_is_exact_to_its_bin_and_not_capped():
    """The summary's median: 0.05% at most off, for fast frames and for frames of several seconds."""
    histogram = LatencyHistogram()
    assert math.isnan(histogram.median())
    for seconds in (0.0021, 0.0385, 0.04, 7.5, 12.0):
        histogram.add(seconds)
    assert histogram.median() == pytest.approx(0.04, rel=5e-4)
    slow = LatencyHistogram()
    for seconds in (3.0, 9.0, 30.0):  # a slow board: beyond any fixed millisecond range
        slow.add(seconds)
    assert slow.median() == pytest.approx(9.0, rel=5e-4)
