"""`siwnet robustness` on a tiny labelled set (the bundled example frames), run as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

REPO = Path(__file__).resolve().parents[2]
BASE = [
    sys.executable,
    "-m",
    "siwnet",
    "robustness",
    "--model",
    str(REPO / "models/siwnet-demo.onnx"),
    "--data",
    str(REPO / "examples/labels.csv"),
    "--calib",
    str(REPO / "examples/camera.yaml"),
    "--limit",
    "3",
]
KINDS = "jpeg:95/25,fog:0.8,exposure:0.9,snow:0.25"


def robustness(*extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([*BASE, *extra], capture_output=True, text=True, timeout=300, check=False)


@pytest.fixture(scope="module")
def result(tmp_path_factory) -> tuple[dict, Path]:
    plot = tmp_path_factory.mktemp("robustness") / "plot.png"
    done = robustness("--kinds", KINDS, "--seed", "3", "--json", "--plot", str(plot))
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), plot


def test_rows_per_kind_and_severity(result):
    data, _ = result
    assert data["frames"] == 3 and data["clean_refused"] == 0
    rows = {(row["kind"], row["severity"]): row for row in data["rows"]}
    assert list(rows) == [("jpeg", 95.0), ("jpeg", 25.0), ("fog", 0.8), ("exposure", 0.9), ("snow", 0.25)]
    clean = data["clean"]
    assert clean["change_p99"] == 0.0 and clean["sigma_ratio"] == 1.0
    for row in rows.values():
        assert row["frames"] + row["refused"] == 3
    # A near-lossless re-encode barely moves the friction; dense fog moves it more than that (or is refused).
    assert rows[("jpeg", 95.0)]["change_p99"] < 0.01
    fog = rows[("fog", 0.8)]
    assert fog["refused"] == 3 or fog["change_p50"] > 5 * rows[("jpeg", 95.0)]["change_p50"]
    assert rows[("jpeg", 95.0)]["benign"] and not rows[("jpeg", 25.0)]["benign"]


def test_same_seed_same_numbers_other_seed_other_draws(result):
    data, _ = result
    again = robustness("--kinds", "snow:0.25", "--seed", "3", "--json")
    other = robustness("--kinds", "snow:0.25", "--seed", "4", "--json")
    snow = next(row for row in data["rows"] if row["kind"] == "snow")
    assert json.loads(again.stdout)["rows"][0] == snow
    assert json.loads(other.stdout)["rows"][0]["change_p50"] != snow["change_p50"]


def test_table_and_plot(result, tmp_path):
    _, plot = result
    image = cv2.imread(str(plot))
    assert image is not None and image.shape[0] > 200 and image.shape[1] > 600
    done = robustness("--kinds", "jpeg:60")
    assert done.returncode == 0
    lines = done.stdout.splitlines()
    assert lines[0].startswith("3 frames of") and "| corruption |" in done.stdout
    assert any(line.startswith("| clean |") for line in lines)
    assert any(line.startswith("| jpeg 60 (benign) | quality | 3 | 0 |") for line in lines)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--kinds", "haze"], "unknown corruption 'haze'"),
        (["--limit", "0"], "--limit must be at least 1"),
        (["--plot", "/nonexistent/folder/p.png"], "folder /nonexistent/folder does not exist"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(extra, message):
    done = robustness(*extra)
    assert done.returncode == 2
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_without_a_calibration_it_says_why():
    command = [part for part in BASE if part not in ("--calib", str(REPO / "examples/camera.yaml"))]
    done = subprocess.run([*command, "--kinds", "fog"], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 2 and "give --calib" in done.stderr


def test_a_frame_of_another_camera_names_its_line(tmp_path):
    import numpy as np

    cv2.imwrite(str(tmp_path / "small.jpg"), np.full((288, 480, 3), 120, np.uint8))
    (tmp_path / "labels.csv").write_text("small.jpg,0.5\n")
    command = [part if part != str(REPO / "examples/labels.csv") else str(tmp_path / "labels.csv") for part in BASE]
    done = subprocess.run([*command, "--kinds", "fog"], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 2 and "line 1: " in done.stderr and "480x288" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
