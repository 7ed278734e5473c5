"""A model's outputs are checked on every run: values the contract rules out are error rows.

The models are tiny ONNX graphs built with onnx.helper that keep the contract's input and
outputs but compute values no SIWNet can give (friction 3.48, sigma -0.5, lower > upper,
outputs of the wrong length), and models whose metadata is unusable.
"""

from __future__ import annotations

import csv
import re

import cv2
import numpy as np
import pytest
from onnx import TensorProto, helper

from siwnet.commands import infer
from siwnet.model_contract import INPUT_NAME, OUTPUT_NAMES, ModelContractError, ModelOutputError
from siwnet.runtime.estimator import FrictionEstimator

GOOD = {"friction": 0.5, "sigma": 0.1, "lower": 0.35, "upper": 0.65}


@pytest.fixture
def value_model(contract_model):
    """value_model(path, values=GOOD, brightness_gain=None, length="N", metadata=None) -> path:
    outputs of contract names and declared shape [N] holding the given constants.

    brightness_gain: friction = gain * mean pixel / 255 instead of a constant (so that one
    batch can hold good and bad frames). length: "N" (as the contract says), "2N" (every
    output twice as long) or "1" (one value whatever the batch). metadata: changes to the
    contract metadata (see contract_model).
    """

    def build(path, values=GOOD, brightness_gain=None, length="N", metadata=None):
        nodes = [
            helper.make_node("Cast", [INPUT_NAME], ["pixels"], to=TensorProto.FLOAT),
            helper.make_node("ReduceMean", ["pixels"], ["mean"], axes=[1, 2, 3], keepdims=0),
            helper.make_node("Sub", ["mean", "mean"], ["zero_n"]),
        ]
        if length == "2N":
            nodes.append(helper.make_node("Concat", ["zero_n", "zero_n"], ["zero"], axis=0))
        elif length == "1":
            nodes += [
                helper.make_node("Constant", [], ["start"], value=helper.make_tensor("a", TensorProto.INT64, [1], [0])),
                helper.make_node("Constant", [], ["end"], value=helper.make_tensor("b", TensorProto.INT64, [1], [1])),
                helper.make_node("Slice", ["zero_n", "start", "end"], ["zero"]),
            ]
        else:
            nodes.append(helper.make_node("Identity", ["zero_n"], ["zero"]))
        for name in OUTPUT_NAMES:
            constant = helper.make_tensor(f"{name}_value", TensorProto.FLOAT, [], [values[name]])
            nodes.append(helper.make_node("Constant", [], [f"{name}_value"], value=constant))
            if name == "friction" and brightness_gain is not None:
                gain = helper.make_tensor("gain", TensorProto.FLOAT, [], [brightness_gain / 255])
                nodes += [
                    helper.make_node("Constant", [], ["gain"], value=gain),
                    helper.make_node("Mul", ["mean", "gain"], [name]),
                ]
            else:
                nodes.append(helper.make_node("Add", ["zero", f"{name}_value"], [name]))
        return contract_model(path, nodes, metadata)

    return build


@pytest.fixture
def frames(tmp_path):
    """A dark and a bright 480x288 frame (small_camera_path's size): mean pixel 51 and 204. One
    pixel of each 2x2 cell stands out (dark frame: 69 levels above the mean, the others 23
    below; bright frame: 78 below, the others 26 above): a uniform frame is no view of the
    road, nor is one without contrast or without a bright part (frame_checks.py)."""
    folder = tmp_path / "frames"
    folder.mkdir()
    rows, columns = np.indices((288, 480))
    odd = ((rows % 2 == 0) & (columns % 2 == 0))[..., None].repeat(3, axis=2)
    cv2.imwrite(str(folder / "a_dark.png"), (51 + np.where(odd, 69, -23)).astype(np.uint8))
    cv2.imwrite(str(folder / "b_bright.png"), (204 + np.where(odd, -78, 26)).astype(np.uint8))
    return folder


def run(model, folder, camera, tmp_path, *extra) -> tuple[int, list[dict]]:
    output = tmp_path / "results.csv"
    # The per-frame output checks are under test: the self-test at load, which would refuse a
    # model that is broken on its known answers already, is skipped.
    code = infer.main(
        [
            str(folder),
            "--model",
            str(model),
            "--calib",
            str(camera),
            "-o",
            str(output),
            "-q",
            "--skip-self-test",
            *extra,
        ]
    )
    with open(output, newline="") as stream:
        return code, list(csv.DictReader(stream))


@pytest.mark.parametrize(
    "values,reason",
    [
        ({**GOOD, "friction": 3.48}, "friction 3.48, outside [0, 1]"),
        ({**GOOD, "sigma": -0.5}, "sigma -0.5; the contract needs sigma > 0"),
        ({**GOOD, "lower": 0.6, "upper": 0.4}, "interval [0.6, 0.4] around friction 0.5"),
        ({**GOOD, "lower": -0.2}, "interval [-0.2, 0.65]"),
        ({**GOOD, "upper": 1.5}, "interval [0.35, 1.5]"),
        ({**GOOD, "friction": 0.7}, "interval [0.35, 0.65] around friction 0.7"),
        ({**GOOD, "sigma": 0.0}, "sigma 0;"),
        ({**GOOD, "sigma": float("inf")}, "non-finite value"),
    ],
)
@pytest.mark.parametrize("batch", ["1", "2"])
@pytest.mark.slow
def test_values_the_contract_rules_out_are_error_rows(
    values, reason, batch, frames, value_model, small_camera_path, tmp_path
):
    model = value_model(tmp_path / "bad.onnx", values)
    code, rows = run(model, frames, small_camera_path, tmp_path, "--batch", batch)
    assert code == 1
    assert [row["status"] for row in rows] == ["error", "error"]
    assert all(reason in row["error"] and row["friction"] == "" for row in rows), rows[0]["error"]


def test_a_conforming_constant_model_gives_ok_rows(frames, value_model, small_camera_path, tmp_path):
    code, rows = run(value_model(tmp_path / "good.onnx"), frames, small_camera_path, tmp_path, "--batch", "2")
    assert code == 0
    assert [(row["status"], float(row["friction"]), float(row["lower"])) for row in rows] == [("ok", 0.5, 0.35)] * 2


def test_only_the_frame_with_bad_values_fails_within_its_batch(frames, value_model, small_camera_path, tmp_path):
    """friction = 3.48 * mean / 255: about 0.696 for the dark frame (ok), 2.78 for the bright one."""
    model = value_model(tmp_path / "gain.onnx", {**GOOD, "lower": 0.0, "upper": 1.0}, brightness_gain=3.48)
    code, rows = run(model, frames, small_camera_path, tmp_path, "--batch", "2")
    assert code == 1
    assert rows[0]["status"] == "ok" and float(rows[0]["friction"]) == pytest.approx(0.696, abs=3e-3)
    assert rows[1]["status"] == "error" and re.search(r"friction 2\.7\d*, outside \[0, 1\]", rows[1]["error"])


@pytest.mark.parametrize(
    "length,batch,found",
    [("2N", "1", "[2] for a batch of 1"), ("2N", "2", "[4] for a batch of 2"), ("1", "2", "[1] for a batch of 2")],
)
def test_outputs_of_the_wrong_length_fail_their_whole_batch(
    length, batch, found, frames, value_model, small_camera_path, tmp_path
):
    """A 2N-long output was cut to N and a 1-long one under --batch 2 crashed the run (IndexError)."""
    code, rows = run(
        value_model(tmp_path / "long.onnx", length=length), frames, small_camera_path, tmp_path, "--batch", batch
    )
    assert code == 1
    assert [row["image"].rsplit("/", 1)[-1] for row in rows] == ["a_dark.png", "b_bright.png"]
    assert all(row["status"] == "error" and f"output 'friction' has shape {found}" in row["error"] for row in rows)
    with pytest.raises(ModelOutputError, match="shape"):
        FrictionEstimator(tmp_path / "long.onnx", None, self_test=False).estimate_bevs(
            np.zeros((int(batch), 324, 324, 3), np.uint8)
        )


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("siwnet.grip_range", "nan,nan", "should be 2 comma-separated finite numbers"),
        ("siwnet.grip_range", "0.82,0.09", "is not increasing"),
        ("siwnet.grip_range", "0.5,0.5", "is not increasing"),
        ("siwnet.grip_range", "0.09,inf", "finite numbers"),
        ("siwnet.interval_level", "nan", "siwnet.interval_level='nan' is not a finite number"),
        ("siwnet.interval_level", "1.5", "interval level 1.5 is not in (0, 1)"),
        ("siwnet.sigma_scale", "nan", "siwnet.sigma_scale='nan' is not a finite number"),
        ("siwnet.sigma_scale", "-1", "is not positive"),
        ("siwnet.mean", "0.4,nan,0.4", "siwnet.mean="),
        ("siwnet.std", "0.1,0.1,0", "must be positive"),
        ("siwnet.grip_range", "1" * 100_000, "... (100000 characters)"),
    ],
)
def test_unusable_metadata_refuses_the_model(
    key, value, message, frames, value_model, small_camera_path, tmp_path, capsys
):
    model = value_model(tmp_path / "meta.onnx", metadata={key: value})
    with pytest.raises(ModelContractError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        FrictionEstimator(model, small_camera_path)
    assert (
        infer.main(
            [str(frames), "--model", str(model), "--calib", str(small_camera_path), "-o", str(tmp_path / "r.csv")]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and len(err) < 400
    assert not (tmp_path / "r.csv").exists()


def test_eval_refuses_to_score_values_the_contract_rules_out(frames, value_model, tmp_path, capsys):
    from siwnet.commands import evaluate

    (frames / "labels.csv").write_text("a_dark.png,0.4\nb_bright.png,0.6\n")
    model = value_model(tmp_path / "bad.onnx", {**GOOD, "friction": 3.48})
    assert evaluate.main(["--model", str(model), "--data", str(frames / "labels.csv")]) == 2
    err = capsys.readouterr().err
    assert (
        err.count("\n") == 1 and "labels.csv line 1: " in err and "a_dark.png: the model returned friction 3.48" in err
    )
