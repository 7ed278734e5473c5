"""The runtime refuses any ONNX file that breaks the model contract, with one clear line.

Small models are built here with onnx.helper (tests may use onnx; the runtime may not).
"""

from __future__ import annotations

import importlib.util

import cv2
import numpy as np
import pytest
from onnx import TensorProto, helper

from siwnet.calibration.calibration import CalibrationError
from siwnet.commands import infer, model_choice
from siwnet.model_contract import INPUT_NAME, OUTPUT_NAMES, ModelContractError
from siwnet.runtime import session
from siwnet.runtime.estimator import FrictionEstimator


@pytest.fixture
def tiny_model(contract_model):
    """tiny_model(path, input_name=INPUT_NAME, **contract_model options) -> path: friction = mean
    pixel / 255, sigma = 0.1, interval friction -/+ 0.1: checkable by hand."""

    def build(path, input_name=INPUT_NAME, **options):
        friction, sigma, lower, upper = OUTPUT_NAMES
        nodes = [
            helper.make_node("Cast", [input_name], ["pixels"], to=TensorProto.FLOAT),
            helper.make_node("ReduceMean", ["pixels"], ["mean"], axes=[1, 2, 3], keepdims=0),
            helper.make_node(
                "Constant", [], ["scale"], value=helper.make_tensor("s", TensorProto.FLOAT, [], [1 / 255])
            ),
            helper.make_node("Constant", [], ["tenth"], value=helper.make_tensor("t", TensorProto.FLOAT, [], [0.1])),
            helper.make_node("Mul", ["mean", "scale"], [friction]),
            helper.make_node("Mul", [friction, "scale"], ["tiny"]),
            helper.make_node("Sub", ["tiny", "tiny"], ["zero"]),
            helper.make_node("Add", ["zero", "tenth"], [sigma]),
            helper.make_node("Sub", [friction, "tenth"], [lower]),
            helper.make_node("Add", [friction, "tenth"], [upper]),
        ]
        return contract_model(path, nodes, input_name=input_name, **options)

    return build


@pytest.fixture
def bad_models(tiny_model, tmp_path):
    text = tmp_path / "notes.onnx"
    text.write_text("not a model\n")
    return {
        "wrong input name": (tiny_model(tmp_path / "name.onnx", input_name="image"), "expected one input named 'bev'"),
        "float input": (
            tiny_model(tmp_path / "float.onnx", input_type=TensorProto.FLOAT),
            "tensor\\(float\\).*needs tensor\\(uint8\\)",
        ),
        "missing output": (tiny_model(tmp_path / "out.onnx", outputs=OUTPUT_NAMES[:-1]), "missing output\\(s\\) upper"),
        "no metadata": (tiny_model(tmp_path / "meta.onnx", with_metadata=False), "no SIWNet metadata"),
        "future format": (
            tiny_model(tmp_path / "v2.onnx", metadata={"siwnet.format": "2"}),
            "format '2' is not supported",
        ),
        "size disagrees": (tiny_model(tmp_path / "size.onnx", metadata={"siwnet.input_size": "256"}), "input size 256"),
        "no grip range": (
            tiny_model(tmp_path / "grip.onnx", metadata={"siwnet.grip_range": None}),
            "missing siwnet.grip_range",
        ),
        "not onnx": (text, "not a loadable ONNX model"),
        "missing file": (tmp_path / "absent.onnx", "model file not found"),
    }


def test_a_conforming_model_is_accepted_and_its_metadata_used(tiny_model, tmp_path, small_camera_path):
    estimator = FrictionEstimator(tiny_model(tmp_path / "good.onnx"), small_camera_path)
    assert estimator.contract.input_size == 324 and estimator.contract.grip_range == (0.09, 0.82)
    assert estimator.contract.interval_level == 0.9 and estimator.contract.quantization == "none"
    frame = np.full((288, 480, 3), 102, np.uint8)  # uniform: the frame checks would refuse it, so unchecked
    estimate = estimator.estimate_bevs(estimator.warp(frame)[None])[0]
    assert estimate.friction == pytest.approx(0.4, abs=1e-6)
    assert (estimate.lower, estimate.upper) == pytest.approx((0.3, 0.5), abs=1e-6)
    assert estimate.grip == pytest.approx(0.09 + 0.4 * 0.73, abs=1e-6)


@pytest.mark.parametrize(
    "kind",
    [
        "wrong input name",
        "float input",
        "missing output",
        "no metadata",
        "future format",
        "size disagrees",
        "no grip range",
        "not onnx",
        "missing file",
    ],
)
def test_contract_breakers_are_refused_by_the_api_and_by_siwnet_infer(
    kind, bad_models, small_camera_path, tmp_path, capsys
):
    path, message = bad_models[kind]
    with pytest.raises(ModelContractError, match=message):
        FrictionEstimator(path, small_camera_path)
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), np.zeros((288, 480, 3), np.uint8))
    code = infer.main([str(frame), "--model", str(path), "--calib", str(small_camera_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("siwnet-infer: ") and str(path) in err
    assert "Traceback" not in err


def test_calibration_whose_bev_differs_from_the_model_input_is_refused(tiny_model, tmp_path, capsys):
    from siwnet.calibration.create import calibration_from_points
    from siwnet.calibration.writing import save_calibration

    camera = tmp_path / "bev256.yaml"
    save_calibration(
        calibration_from_points((480, 288), [[150, 60], [330, 60], [470, 280], [10, 280]], bev_size=(256, 256)), camera
    )
    model = tiny_model(tmp_path / "good.onnx")
    cv2.imwrite(str(tmp_path / "frame.png"), np.zeros((288, 480, 3), np.uint8))
    with pytest.raises(CalibrationError, match="expects a 324x324 BEV but the calibration gives 256x256"):
        FrictionEstimator(model, camera)
    assert infer.main([str(tmp_path), "--model", str(model), "--calib", str(camera)]) == 2
    assert "bev_size: [324, 324]" in capsys.readouterr().err


def test_missing_default_model_and_bad_calibration_say_what_to_do(
    tiny_model, tmp_path, small_camera_path, monkeypatch, capsys
):
    frame = tmp_path / "frame.png"
    cv2.imwrite(str(frame), np.zeros((288, 480, 3), np.uint8))
    monkeypatch.setattr(
        model_choice, "DEFAULT_MODEL", tmp_path / "not-installed.onnx"
    )  # what siwnet-infer resolves with
    assert infer.main([str(frame), "--calib", str(small_camera_path)]) == 2
    err = capsys.readouterr().err
    assert "default model" in err and "not installed" in err and "--model FILE" in err
    broken = tmp_path / "broken.yaml"
    broken.write_text("image_width: 480\n")
    assert infer.main([str(frame), "--model", str(tiny_model(tmp_path / "m.onnx")), "--calib", str(broken)]) == 2
    err = capsys.readouterr().err
    assert str(broken) in err and err.count("\n") == 1


def test_unavailable_providers_are_refused_with_how_to_get_them(
    tiny_model, tmp_path, small_camera_path, monkeypatch, capsys
):
    model = tiny_model(tmp_path / "good.onnx")
    cv2.imwrite(str(tmp_path / "frame.png"), np.zeros((288, 480, 3), np.uint8))
    monkeypatch.setattr(session, "OPENVINO_PLUGIN_MODULE", "no_such_openvino_plugin")
    # how to get it: the plugin, and on onnxruntime before 1.23 a newer onnxruntime with it
    with pytest.raises(session.ProviderError, match=r"pip install (-U onnxruntime )?onnxruntime-ep-openvino"):
        FrictionEstimator(model, small_camera_path, provider="openvino")
    assert (
        infer.main([str(tmp_path), "--model", str(model), "--calib", str(small_camera_path), "--provider", "warp9"])
        == 2
    )
    assert "'warp9' is not available" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("onnxruntime_ep_openvino") is None, reason="OpenVINO plugin not installed")
def test_openvino_plugin_runs_the_model_like_the_cpu_provider(tiny_model, tmp_path, small_camera_path):
    model = tiny_model(tmp_path / "good.onnx")
    frame = np.random.default_rng(0).integers(0, 256, (288, 480, 3), dtype=np.uint8)
    cpu = FrictionEstimator(model, small_camera_path).estimate(frame)
    openvino = FrictionEstimator(model, small_camera_path, provider="openvino")
    assert openvino.session.get_providers()[0] == "OpenVINOExecutionProvider"
    assert openvino.estimate(frame).friction == pytest.approx(cpu.friction, abs=1e-3)
