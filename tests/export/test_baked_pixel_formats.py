"""A baked model gets its frames in its own pixel format from every source, run through the commands.

Models baked for bgr, rgb and nv12 run as a user runs them (siwnet-infer on JPEG and PNG
files, siwnet eval, siwnet fleet, siwnet-stream on a video file and on an MJPEG camera over
HTTP), and their rows are compared with the plain model's on the same frames. bgr and rgb
equal the two-step pipeline, nv12 stays within docs/deployment.md's NV12 figure. The bags'
encodings and DDS are in tests/ros/test_baked_frame_formats.py. Also the pictures (siwnet-infer
--render, the live page's /api/frame.jpg): their inset is the BEV the model computes.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("onnx")  # siwnet bake needs the [bake] extra

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp

pytestmark = pytest.mark.slow  # every command end to end, once per pixel format

REPO = Path(__file__).resolve().parents[2]
CAMERA = REPO / "examples" / "camera.yaml"
MODEL = REPO / "models" / "siwnet-demo.onnx"
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))
BIN = Path(sys.executable).parent
FORMATS = ("bgr", "rgb", "nv12")
# docs/deployment.md: a baked model's outputs equal the two-step pipeline's (rows carry 8
# digits); NV12 against BGR on the example frames: at most 0.0047 (fp32) as files, 0.0078
# once written into an MJPG video.
AGREE = {"bgr": 1e-5, "rgb": 1e-5, "nv12": 0.01}
INSET = (slice(10, 368), slice(1280 - 358 - 10, 1270))  # batch/render.py's inset, 1280-wide picture


def run(*command, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(c) for c in command], check=False, capture_output=True, text=True, timeout=timeout, cwd=REPO
    )


def csv_rows(path: Path) -> dict[str, dict[str, str]]:
    with open(path, newline="") as file:
        return {row["image"]: row for row in csv.DictReader(file)}


def assert_rows_agree(rows: dict, reference: dict, pixel_format: str, key: str = "friction") -> None:
    assert rows.keys() == reference.keys() and rows
    for name, row in rows.items():
        assert row["status"] == reference[name]["status"] == "ok", (name, row)
        difference = abs(float(row[key]) - float(reference[name][key]))
        assert difference <= AGREE[pixel_format], (pixel_format, name, row[key], reference[name][key])


@pytest.fixture(scope="module")
def baked(tmp_path_factory) -> dict[str, Path]:
    """The demo model baked for the example camera in each pixel format, by `siwnet bake`."""
    folder = tmp_path_factory.mktemp("baked")
    models = {}
    for pixel_format in FORMATS:
        models[pixel_format] = folder / f"{pixel_format}.onnx"
        done = run(
            BIN / "siwnet", "bake", MODEL, "--calib", CAMERA, "--input", pixel_format, "-o", models[pixel_format]
        )
        assert done.returncode == 0, done.stderr
    return models


@pytest.fixture(scope="module")
def image_folder(tmp_path_factory) -> Path:
    """The example JPEGs and PNG copies of three of them."""
    folder = tmp_path_factory.mktemp("images")
    for path in FRAMES:
        shutil.copy(path, folder / path.name)
    for path in FRAMES[:3]:
        assert cv2.imwrite(str(folder / f"{path.stem}.png"), cv2.imread(str(path)))
    return folder


def plain_rows(inputs, tmp_path: Path, *extra) -> dict:
    """siwnet-infer's rows of the plain model with the camera file, at full decode (as the baked model)."""
    out = tmp_path / "plain.csv"
    done = run(
        BIN / "siwnet-infer", *inputs, "--model", MODEL, "--calib", CAMERA, "--decode", "full", *extra, "-o", out
    )
    assert done.returncode == 0, done.stderr
    return csv_rows(out)


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_image_files_reach_the_model_in_its_format(baked, image_folder, tmp_path, pixel_format):
    out = tmp_path / "baked.csv"
    done = run(BIN / "siwnet-infer", image_folder, "--model", baked[pixel_format], "-o", out)
    assert done.returncode == 0, done.stderr
    rows = csv_rows(out)
    assert len(rows) == len(FRAMES) + 3
    assert_rows_agree(rows, plain_rows([image_folder], tmp_path), pixel_format)
    icy = rows[str(image_folder / "000003.jpg")]
    assert float(icy["friction"]) < 0.3  # the icy frame: 0.187 (fed BGR, the rgb model said 0.974)


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_eval_predictions(baked, tmp_path, pixel_format):
    labels = REPO / "examples" / "labels.csv"
    done = run(
        BIN / "siwnet",
        "eval",
        "--model",
        baked[pixel_format],
        "--data",
        labels,
        "--predictions",
        tmp_path / "baked.csv",
    )
    assert done.returncode == 0, done.stderr
    done = run(
        BIN / "siwnet",
        "eval",
        "--model",
        MODEL,
        "--calib",
        CAMERA,
        "--decode",
        "full",
        "--data",
        labels,
        "--predictions",
        tmp_path / "plain.csv",
    )
    assert done.returncode == 0, done.stderr
    rows, reference = (csv_rows(tmp_path / name) for name in ("baked.csv", "plain.csv"))
    assert len(rows) == len(FRAMES)
    for row in (*rows.values(), *reference.values()):
        row.setdefault("status", "ok")
    assert_rows_agree(rows, reference, pixel_format)


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_fleet(baked, image_folder, tmp_path, pixel_format):
    out = tmp_path / "fleet.csv"
    done = run(
        BIN / "siwnet",
        "fleet",
        image_folder,
        "--model",
        baked[pixel_format],
        "--workers",
        "1",
        "-q",
        "-o",
        out,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert_rows_agree(csv_rows(out), plain_rows([image_folder], tmp_path), pixel_format)


def stream_records(source, model: Path, tmp_path: Path, *extra) -> list[dict]:
    out = tmp_path / f"records-{model.stem}.jsonl"
    done = run(
        BIN / "siwnet-stream", source, "--model", model, "--max-frame-age", "600000", "-o", out, "--quiet", *extra
    )
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in out.read_text().splitlines()]


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    """The example frames as an MJPG video file."""
    path = tmp_path_factory.mktemp("video") / "drive.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (1920, 1024))
    for frame in FRAMES:
        writer.write(cv2.imread(str(frame)))
    writer.release()
    return path


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_video_file(baked, video, tmp_path, pixel_format):
    records = stream_records(video, baked[pixel_format], tmp_path, "--every-frame")
    plain = stream_records(video, MODEL, tmp_path, "--every-frame", "--calib", CAMERA)
    rows, reference = ({str(r["frame"]): {**r, "friction": str(r["friction"])} for r in rs} for rs in (records, plain))
    assert len(rows) == len(FRAMES)
    assert_rows_agree(rows, reference, pixel_format)


def mjpeg_server(frames: list[bytes], fps: float):
    spec = importlib.util.spec_from_file_location("mjpeg_server", REPO / "benchmarks" / "mjpeg_server.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.MjpegServer(frames, fps=fps)


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_mjpeg_camera_over_http(baked, tmp_path, pixel_format):
    reference = plain_rows(FRAMES, tmp_path)
    with mjpeg_server([path.read_bytes() for path in FRAMES], fps=8) as camera:
        records = stream_records(camera.url, baked[pixel_format], tmp_path, "--duration", "8", "--threads", "1")
    estimated = [r for r in records if r["status"] in ("ok", "late")]
    assert len(estimated) >= 3
    # The camera sends the example frames in turn, counted per client from 0.
    rows = {
        str(FRAMES[r["frame"] % len(FRAMES)]) + f"#{r['frame']}": {**r, "friction": str(r["friction"]), "status": "ok"}
        for r in estimated
    }
    expanded = {name: reference[name.split("#")[0]] for name in rows}
    assert_rows_agree(rows, expanded, pixel_format)


def shown_bev(frame: np.ndarray) -> np.ndarray:
    """The plain pipeline's BEV of a frame as the picture's inset shows it."""
    bev = BevWarp(load_calibration(CAMERA)).warp(frame)
    return cv2.resize(bev, (358, 358), interpolation=cv2.INTER_AREA)


def inset_difference(picture: np.ndarray, frame: np.ndarray) -> float:
    assert picture.shape == (683 + 120, 1280, 3)
    return float(np.abs(picture[INSET].astype(int) - shown_bev(frame)).mean())


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_render_shows_the_bev_the_model_computes(baked, tmp_path, pixel_format):
    done = run(
        BIN / "siwnet-infer",
        FRAMES[3],
        "--model",
        baked[pixel_format],
        "--render",
        tmp_path / "render",
        "-o",
        tmp_path / "r.csv",
    )
    assert done.returncode == 0, done.stderr
    (picture,) = (tmp_path / "render").iterdir()
    # JPEG's loss (and, for NV12, the chroma at half resolution) only; the whole squashed
    # frame in the inset differs by about 30.
    assert inset_difference(cv2.imread(str(picture)), cv2.imread(str(FRAMES[3]))) < 4.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def fetch(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=30) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as error:
        return error.code, error.read()


@pytest.mark.parametrize("pixel_format", FORMATS)
def test_live_page_frame_shows_the_bev_the_model_computes(baked, tmp_path, pixel_format):
    port = free_port()
    with mjpeg_server([FRAMES[3].read_bytes()], fps=5) as camera:
        process = subprocess.Popen(
            [
                str(BIN / "siwnet-stream"),
                camera.url,
                "--model",
                str(baked[pixel_format]),
                "--threads",
                "1",
                "--http",
                f"127.0.0.1:{port}",
                "--duration",
                "60",
                "-o",
                str(tmp_path / "r.jsonl"),
            ],
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert "live page on http://127.0.0.1:" in process.stderr.readline()
            deadline = time.monotonic() + 60
            status, body = fetch(f"http://127.0.0.1:{port}/api/frame.jpg")
            while status == 404 and time.monotonic() < deadline:  # no frame estimated yet
                time.sleep(0.2)
                status, body = fetch(f"http://127.0.0.1:{port}/api/frame.jpg")
        finally:
            process.send_signal(2)
            process.wait(30)
    assert status == 200, body[:300]
    picture = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
    assert inset_difference(picture, cv2.imread(str(FRAMES[3]))) < 4.0


def test_only_a_frame_of_nv12_shape_is_taken_as_converted(baked):
    from siwnet.runtime.baked_frames import bgr_to_nv12
    from siwnet.runtime.estimator import FrictionEstimator

    frame = cv2.imread(str(FRAMES[3]))
    nv12, rgb, bgr = (FrictionEstimator(baked[name], None) for name in ("nv12", "rgb", "bgr"))
    assert np.array_equal(nv12.warp(bgr_to_nv12(frame)), nv12.warp(frame))
    assert np.array_equal(rgb.warp(frame), frame[..., ::-1])  # a 3-channel frame is BGR, always converted
    assert np.array_equal(bgr.warp(frame), frame)
    for model in (rgb, bgr):  # an NV12 array is no frame for them
        with pytest.raises(ValueError, match=r"frame of shape \[1536, 1920\] does not fit"):
            model.warp(bgr_to_nv12(frame))
