"""The frame checks in siwnet-infer rows, a fleet scorer's rows and siwnet eval's refused frames (siwnet-stream:
tests/stream/test_unusable_frames.py). A frame without a usable view of the road is an error with the reason."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.reading import load_calibration
from siwnet.commands import evaluate, infer
from siwnet.fleet.scoring import FrameScorer
from siwnet.models import DEFAULT_INT8_MODEL


def unusable_frames(folder, repo_root) -> dict[str, str]:
    """name -> words the reason gives: a black frame, a white one, one whose ROI is painted grey; and a good one."""
    folder.mkdir(exist_ok=True)
    good = repo_root / "examples" / "frames" / "000000.jpg"
    shutil.copy(good, folder / "a_good.jpg")
    covered = cv2.imread(str(good))
    covered[640:] = 128
    frames = {
        "b_black.jpg": np.zeros((1024, 1920, 3), np.uint8),
        "c_white.png": np.full((1024, 1920, 3), 255, np.uint8),
        "d_covered.jpg": covered,
    }
    for name, image in frames.items():
        cv2.imwrite(str(folder / name), image)
    return {
        "a_good.jpg": "",
        "b_black.jpg": "the whole frame is black",
        "c_white.png": "the whole frame is white",
        "d_covered.jpg": "the road region is uniform",
    }


def test_siwnet_infer_gives_error_rows_for_frames_without_a_view_of_the_road(tmp_path, repo_root):
    expected = unusable_frames(tmp_path / "frames", repo_root)
    out = tmp_path / "rows.csv"
    code = infer.main(
        [
            str(tmp_path / "frames"),
            "--int8",
            "--calib",
            str(repo_root / "examples" / "camera.yaml"),
            "-o",
            str(out),
            "--quiet",
        ]
    )
    assert code == 1  # some frames failed, the others have rows
    rows = {Path(row["image"]).name: row for row in csv.DictReader(out.open())}
    assert rows["a_good.jpg"]["status"] == "ok" and rows["a_good.jpg"]["friction"]
    for name, words in expected.items():
        if words:
            assert rows[name]["status"] == "error" and rows[name]["friction"] == "", rows[name]
            assert rows[name]["error"].startswith("no view of the road") and words in rows[name]["error"]


def test_a_fleet_scorer_gives_the_same_error_rows(tmp_path, repo_root):
    expected = unusable_frames(tmp_path / "frames", repo_root)
    scorer = FrameScorer(DEFAULT_INT8_MODEL.read_bytes(), load_calibration(repo_root / "examples" / "camera.yaml"))
    names = sorted(expected)
    columns = scorer({"image": np.array(names), "location": np.array([str(tmp_path / "frames" / n) for n in names])})
    statuses = dict(zip(columns["image"], columns["status"]))
    errors = dict(zip(columns["image"], columns["error"]))
    assert statuses["a_good.jpg"] == "ok"
    for name, words in expected.items():
        if words:
            assert statuses[name] == "error" and words in errors[name]


def test_siwnet_eval_scores_the_frames_it_accepts_and_counts_those_it_refused(tmp_path, repo_root, capsys):
    unusable_frames(tmp_path / "frames", repo_root)
    for index in range(1, 4):
        shutil.copy(repo_root / "examples" / "frames" / f"00000{index}.jpg", tmp_path / "frames" / f"e{index}.jpg")
    labels = tmp_path / "labels.csv"
    labels.write_text(
        "".join(
            f"frames/{name},0.5\n"
            for name in ("a_good.jpg", "b_black.jpg", "e1.jpg", "d_covered.jpg", "e2.jpg", "e3.jpg")
        )
    )
    predictions = tmp_path / "predictions.csv"
    assert (
        evaluate.main(
            [
                "--model",
                str(DEFAULT_INT8_MODEL),
                "--data",
                str(labels),
                "--calib",
                str(repo_root / "examples" / "camera.yaml"),
                "--json",
                "--predictions",
                str(predictions),
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert result["frames"] == 4 and result["frames_refused"] == 2
    assert result["refused"][0].endswith(
        "b_black.jpg: no view of the road: the whole frame is black "
        "(lens covered, camera dark or failing?); the frame was not used"
    )
    scored = [Path(row["image"]).name for row in csv.DictReader(predictions.open())]
    assert scored == ["a_good.jpg", "e1.jpg", "e2.jpg", "e3.jpg"]
    assert (
        evaluate.main(
            [
                "--model",
                str(DEFAULT_INT8_MODEL),
                "--data",
                str(labels),
                "--calib",
                str(repo_root / "examples" / "camera.yaml"),
            ]
        )
        == 0
    )
    assert "2 more refused by the frame checks and not scored" in capsys.readouterr().out
