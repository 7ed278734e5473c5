"""benchmarks/compare_engines.py in quick mode: one run, a well-formed table (no timing thresholds)."""

import re
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("scipy")
pytest.importorskip("onnxruntime.quantization")

from siwnet.export import quantize
from siwnet.export.onnx_export import save_model
from siwnet.export.self_test import stamp_self_test
from siwnet.training.checkpoint import load_checkpoint

COLUMNS = 11
ENGINES = "pytorch,ort-fp32,ort-int8,openvino-int8"


@pytest.fixture(scope="module")
def frames_folder(tmp_path_factory, write_frames):
    """Two 480x288 PNG frames of the small test camera with some texture."""
    folder = tmp_path_factory.mktemp("frames")
    write_frames(folder, 2, seed=4, suffix=".png")
    return folder


@pytest.fixture(scope="module")
def int8_model(checkpoint_path, tmp_path_factory):
    """The random fixture checkpoint quantised on four BEVs (no drift check: only its speed is measured here)."""
    rng = np.random.default_rng(5)
    bevs = rng.integers(0, 256, (4, 324, 324, 3), dtype=np.uint8)
    _, int8 = quantize.build_int8_models(load_checkpoint(checkpoint_path), bevs)
    # Its own outputs as its known answers: a random network quantised on noise is no model
    # to hold to the fp32 one, and the runtime refuses a model without a self-test.
    stamp_self_test(int8, int8, bevs, verify=False)
    path = tmp_path_factory.mktemp("int8") / "random-int8.onnx"
    save_model(int8, path)
    return path


@pytest.fixture(scope="module")
def script(repo_root):
    return repo_root / "benchmarks" / "compare_engines.py"


@pytest.fixture(scope="module")
def quick_run(script, onnx_model_path, int8_model, checkpoint_path, frames_folder, small_camera_path, tmp_path_factory):
    output = tmp_path_factory.mktemp("results") / "RESULTS.md"
    done = subprocess.run(
        [
            sys.executable,
            str(script),
            "--model",
            str(onnx_model_path),
            "--int8",
            str(int8_model),
            "--checkpoint",
            str(checkpoint_path),
            "--frames",
            str(frames_folder),
            "--calib",
            str(small_camera_path),
            "--engines",
            ENGINES,
            "--quick",
            "--output",
            str(output),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    return done, output


def table_rows(text: str) -> list[list[str]]:
    rows = [line for line in text.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in row.strip("|").split("|")] for row in rows]


@pytest.mark.slow
def test_quick_run_writes_and_prints_the_table(quick_run):
    done, output = quick_run
    assert done.returncode == 0, done.stderr[-2000:]
    text = output.read_text()
    assert text.strip() == done.stdout.strip()
    assert re.search(r"- date: \d{4}-\d\d-\d\d \d\d:\d\d UTC", text)
    assert "- CPU: " in text and "pinned to cores" in text
    assert re.search(r"2-core sgemm: \d+ GFLOP/s", text)


@pytest.mark.slow
def test_table_is_well_formed(quick_run):
    _, output = quick_run
    rows = table_rows(output.read_text())
    header, rule, body = rows[0], rows[1], rows[2:]
    assert len(header) == COLUMNS and header[0] == "engine" and "model median ms" in header
    assert len(rule) == COLUMNS and all(set(cell) <= set("-:") for cell in rule)
    labels = [row[0] for row in body]
    assert labels[:3] == [
        "(a) PyTorch eager fp32, Python preprocessing, scipy interval",
        "(b) onnxruntime CPU fp32 (siwnet runtime)",
        "(c) onnxruntime CPU int8",
    ]
    for row in body:
        assert len(row) == COLUMNS
        model_median, model_p99, frame_median, frame_p99 = (float(cell) for cell in row[2:6])
        assert 0 < model_median <= model_p99 and 0 < frame_median <= frame_p99
        assert model_median <= frame_median  # the frame includes the model call
        assert row[8].endswith("%")
    reference, runtime_fp32, runtime_int8 = body[0], body[1], body[2]
    assert reference[6] == "1.000" and reference[7] == "1.000"
    assert [runtime_fp32[1], runtime_int8[1]] == ["fp32", "int8"]


@pytest.mark.slow
def test_engines_agree_where_they_should(quick_run):
    """(a) and (b) are the same fp32 model: their results agree to float precision; int8 differs, a little."""
    _, output = quick_run
    body = table_rows(output.read_text())[2:]
    reference, runtime_fp32 = body[0], body[1]
    assert float(runtime_fp32[9]) == 0.0 and float(runtime_fp32[10]) == 0.0
    assert float(reference[9]) < 1e-4 and float(reference[10]) < 1e-4


@pytest.mark.slow
def test_goals_are_evaluated(quick_run):
    _, output = quick_run
    text = output.read_text()
    assert re.search(r"- \(b\) / \(a\): \d+\.\d\d \(goal <= 0\.5\) (met|MISSED)", text)
    assert re.search(r"- \(c\) / \(a\): \d+\.\d\d \(goal <= 0\.2\) (met|MISSED)", text)


@pytest.mark.slow
def test_openvino_row_or_the_reason_it_is_missing(quick_run):
    _, output = quick_run
    text = output.read_text()
    measured = "(e) OpenVINO runtime int8 |" in text
    assert measured or "not measured: (e) OpenVINO runtime int8: openvino is not installed" in text


def test_bad_arguments_exit_2_with_one_line(script, tmp_path, onnx_model_path):
    done = subprocess.run(
        [
            sys.executable,
            str(script),
            "--model",
            str(onnx_model_path),
            "--int8",
            str(tmp_path / "absent.onnx"),
            "--checkpoint",
            str(onnx_model_path),
            "--frames",
            str(tmp_path),
            "--quick",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "--int8" in done.stderr and "does not exist" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
