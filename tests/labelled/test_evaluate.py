"""`siwnet eval` scores the deployed pipeline: the numbers it scores are siwnet-infer's."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from siwnet.calibration.create import calibration_from_points
from siwnet.calibration.warp import resize_bev_image
from siwnet.calibration.writing import save_calibration
from siwnet.commands import infer
from siwnet.labelled.evaluate import evaluate
from siwnet.runtime.estimator import FrictionEstimator

# The ROI's far edge spans 880 px for 324 BEV pixels: siwnet-infer decodes these JPEGs at half size.
WIDE = calibration_from_points((1280, 640), [[200, 100], [1080, 100], [1270, 630], [10, 630]], camera_name="wide")
OUTPUTS = ("friction", "sigma", "lower", "upper")


@pytest.fixture(scope="module")
def wide_set(tmp_path_factory, write_frames):
    """Six labelled 1280x640 JPEG frames of the wide camera, and its calibration file."""
    folder = tmp_path_factory.mktemp("wide-set")
    frames = write_frames(folder, 6, seed=5, size=(1280, 640), name="w{}", grain=16, noise=8, quality=90)
    labels = [f"{path.name},{0.2 + 0.1 * index:.2f}\n" for index, path in enumerate(frames)]
    (folder / "labels.csv").write_text("".join(labels))
    save_calibration(WIDE, folder / "wide.yaml")
    return folder


def predictions(path) -> dict[str, list[float]]:
    with open(path, newline="") as stream:
        rows = list(csv.DictReader(stream))
    return {name: [float(row[name]) for row in rows] for name in OUTPUTS}


@pytest.mark.slow
def test_eval_scores_what_siwnet_infer_outputs(wide_set, onnx_model_path, tmp_path):
    assert FrictionEstimator(onnx_model_path, wide_set / "wide.yaml").reduction == 2
    evaluate(onnx_model_path, wide_set / "labels.csv", wide_set / "wide.yaml", predictions_csv=tmp_path / "eval.csv")
    inferred = tmp_path / "infer.csv"
    assert (
        infer.main(
            [
                str(wide_set),
                "--model",
                str(onnx_model_path),
                "--calib",
                str(wide_set / "wide.yaml"),
                "-o",
                str(inferred),
                "-q",
            ]
        )
        == 0
    )
    scored, deployed = predictions(tmp_path / "eval.csv"), predictions(inferred)
    for name in OUTPUTS:
        assert np.abs(np.array(scored[name]) - np.array(deployed[name])).max() < 2e-6, name

    # The full-size decode is another pipeline: eval says so only when asked for it.
    evaluate(
        onnx_model_path,
        wide_set / "labels.csv",
        wide_set / "wide.yaml",
        predictions_csv=tmp_path / "full.csv",
        decode="full",
    )
    full = predictions(tmp_path / "full.csv")
    assert np.abs(np.array(full["friction"]) - np.array(scored["friction"])).max() > 1e-6


def test_without_a_calibration_the_images_are_bevs(tmp_path, onnx_model_path, textured_frame):
    crops = [textured_frame(8, (400, 352), grain=16, noise=8), textured_frame(9, (324, 324), grain=16, noise=8)]
    for index, crop in enumerate(crops):
        cv2.imwrite(str(tmp_path / f"crop{index}.png"), crop)
    (tmp_path / "labels.csv").write_text("crop0.png,0.3\ncrop1.png,0.6\n")
    evaluate(onnx_model_path, tmp_path / "labels.csv", predictions_csv=tmp_path / "eval.csv")
    estimator = FrictionEstimator(onnx_model_path, None)
    expected = estimator.estimate_bevs(np.stack([resize_bev_image(crop, 324) for crop in crops]))
    scored = predictions(tmp_path / "eval.csv")
    assert np.abs(np.array(scored["friction"]) - expected.friction).max() < 2e-6


@pytest.mark.slow
def test_eval_refuses_bad_inputs_in_one_line(wide_set, onnx_model_path, tmp_path):
    command = [sys.executable, "-m", "siwnet", "eval", "--data", str(wide_set / "labels.csv")]
    missing = subprocess.run(command + ["--model", str(tmp_path / "none.onnx")], capture_output=True, text=True)
    assert missing.returncode == 2 and "model file not found" in missing.stderr
    assert missing.stderr.count("\n") == 1 and "Traceback" not in missing.stderr
    other_camera = tmp_path / "other.yaml"
    save_calibration(calibration_from_points((640, 320), [[100, 50], [540, 50], [635, 315], [5, 315]]), other_camera)
    wrong = subprocess.run(
        command + ["--model", str(onnx_model_path), "--calib", str(other_camera), "--json"],
        capture_output=True,
        text=True,
    )
    assert wrong.returncode == 2 and "line 1" in wrong.stderr and "1280x640" in wrong.stderr
    assert wrong.stdout == ""
    ok = subprocess.run(
        command + ["--model", str(onnx_model_path), "--calib", str(wide_set / "wide.yaml"), "--json"],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0 and json.loads(ok.stdout)["frames"] == 6
