"""onnxruntime's own log never follows siwnet-infer's one-line error on stderr.

A model that fails while it runs made onnxruntime print a coloured multi-line ERROR log
beside the error row; the session now logs fatal messages only, since every error also
comes back as an exception that siwnet reports in one line.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from onnx import TensorProto, helper

from siwnet.model_contract import INPUT_NAME, OUTPUT_NAMES


def failing_reshape(contract_model, path: Path) -> Path:
    """Loads, then fails in every run: a Reshape of the whole BEV to 7 values."""
    shape = helper.make_tensor("shape", TensorProto.INT64, [1], [7])
    first, *others = OUTPUT_NAMES
    return contract_model(
        path,
        [
            helper.make_node("Cast", [INPUT_NAME], ["pixels"], to=TensorProto.FLOAT),
            helper.make_node("Constant", [], ["shape"], value=shape),
            helper.make_node("Reshape", ["pixels", "shape"], [first]),
            *(helper.make_node("Identity", [first], [name]) for name in others),
        ],
    )


def unknown_operator(contract_model, path: Path) -> Path:
    """Not loadable: onnx.checker refuses it too, so it is saved unchecked."""
    return contract_model(
        path, [helper.make_node("NoSuchOperator", [INPUT_NAME], [name]) for name in OUTPUT_NAMES], check=False
    )


@pytest.mark.parametrize(
    "build,code,words", [(failing_reshape, 1, "0 ok, 1 failed"), (unknown_operator, 2, "not a loadable ONNX model")]
)
def test_stderr_holds_exactly_siwnet_infers_line(build, code, words, contract_model, small_camera_path, tmp_path):
    model = build(contract_model, tmp_path / "model.onnx")
    # Textured, with contrast and a bright part: a uniform or hazy frame is no view of the road (frame_checks.py).
    checker = np.indices((288, 480)).sum(axis=0) // 2 % 2 * 90 + 60
    cv2.imwrite(str(tmp_path / "frame.png"), checker.astype(np.uint8)[..., None].repeat(3, axis=2))
    output = tmp_path / "results.csv"
    result = subprocess.run(
        [
            str(Path(sys.executable).parent / "siwnet-infer"),
            str(tmp_path / "frame.png"),
            "--model",
            str(model),
            "--calib",
            str(small_camera_path),
            "-o",
            str(output),
            # a model that fails every run has no answers to check at load
            "--skip-self-test",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == code
    # The line that says the self-test was skipped, then siwnet-infer's own line, and nothing else.
    note, line = result.stderr.splitlines(keepends=True)
    assert note.startswith("siwnet-infer: --skip-self-test:")
    assert line.startswith("siwnet-infer: ") and line.endswith("\n") and words in line
    assert "\x1b[" not in result.stderr and "[E:onnxruntime" not in result.stderr
    if code == 1:
        assert "inference failed" in output.read_text() and "Reshape" in output.read_text()
