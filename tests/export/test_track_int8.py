"""The int8 per-track model: the int8 gate holds the track outputs to the whole-ROI limits, and the
network is quantised by the int8 export's own recipe, its track heads reading the dequantised feature map."""

from __future__ import annotations

import json

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime.quantization")

from onnx import helper, numpy_helper  # noqa: E402

from siwnet.export import ExportError, drift, quantize  # noqa: E402
from siwnet.export.drift import Conditions  # noqa: E402
from siwnet.models import DEFAULT_INT8_MODEL, TRACKS_MODEL  # noqa: E402
from siwnet.synth.scene import LIGHTINGS, SURFACE_STATES  # noqa: E402


def every_condition(frames: int) -> Conditions:
    return Conditions(
        tuple(SURFACE_STATES[i % 5] for i in range(frames)), tuple(LIGHTINGS[i % 3] for i in range(frames))
    )


@pytest.fixture(scope="module")
def tracks_fp32():
    return onnx.load(str(TRACKS_MODEL))


@pytest.fixture(scope="module")
def held_out_bevs():
    """200 road-like textures (the self-test's generator)."""
    from siwnet.runtime.known_answers import TextureSpec, known_inputs

    specs = [TextureSpec(seed, (90 + seed % 90, 100 + seed % 70, 110 + seed % 50), (30, 28, 26)) for seed in range(200)]
    return known_inputs(specs, (324, 324, 3))


def offset_output(model: onnx.ModelProto, output: str, offset: float) -> onnx.ModelProto:
    """A stand-in 'int8' model: the fp32 model with `offset` added to one output on every frame."""
    crafted = onnx.ModelProto()
    crafted.CopyFrom(model)
    graph = crafted.graph
    for node in graph.node:
        node.output[:] = [f"{output}_fp32" if name == output else name for name in node.output]
        node.input[:] = [f"{output}_fp32" if name == output else name for name in node.input]
    graph.initializer.append(numpy_helper.from_array(np.array([offset], np.float32), "crafted_offset"))
    graph.node.append(helper.make_node("Add", [f"{output}_fp32", "crafted_offset"], [output]))
    return crafted


@pytest.mark.slow
@pytest.mark.parametrize("output", ["friction_left", "upper_right"])
def test_the_gate_refuses_a_tracks_model_whose_track_drifts(tracks_fp32, held_out_bevs, output):
    """A track output off by more than its limit is refused, though every whole-ROI output is the fp32 one."""
    offset = 0.012 if output.startswith("friction") else 0.021
    crafted = offset_output(tracks_fp32, output, offset)
    with pytest.raises(ExportError, match="drifts from fp32, not written") as refused:
        quantize.pass_gate(crafted, tracks_fp32, held_out_bevs[:8], held_out_bevs, None, every_condition(200))
    message = str(refused.value)
    track = output.split("_")[1]
    kind = "friction" if output.startswith("friction") else "bound"
    assert f"{track} track: " in message and f"p99 |{kind} diff| {offset:.4f}" in message.split(f"{track} track: ")[1]
    assert "p99 |friction diff| 0.0000" in message  # the whole-ROI outputs alone would have passed
    assert drift.DRIFT_KEY not in {p.key for p in crafted.metadata_props}


@pytest.mark.slow
def test_a_passing_tracks_model_carries_each_tracks_figures(tracks_fp32, held_out_bevs):
    crafted = offset_output(tracks_fp32, "friction_right", 0.004)
    metadata = {p.key: p.value for p in crafted.metadata_props}
    quantize.set_metadata(crafted, metadata | {quantize.QUANTIZATION_KEY: quantize.QUANTIZATION})  # int8 limits
    report = quantize.pass_gate(crafted, tracks_fp32, held_out_bevs[:8], held_out_bevs, None, every_condition(200))
    stamped = json.loads({p.key: p.value for p in crafted.metadata_props}[drift.DRIFT_KEY])
    assert set(stamped["tracks"]) == {"left", "right"}
    assert stamped["tracks"]["right"]["friction"] == pytest.approx(0.004, abs=1e-6)
    assert stamped["tracks"]["left"]["friction"] == 0.0 and stamped["friction"] == 0.0
    assert stamped["tracks"]["right"]["friction_bound"] >= stamped["tracks"]["right"]["friction"]
    assert report.tracks["right"]["friction"] == pytest.approx(0.004, abs=1e-6)


def test_a_whole_roi_int8_model_is_not_taken_for_a_tracks_model(tracks_fp32, held_out_bevs):
    """Compared with a per-track fp32 model, an int8 model without track outputs is refused, not half-checked."""
    with pytest.raises(ExportError, match=r"do not have the same outputs \(friction_left, friction_right"):
        drift.measure_drift(tracks_fp32, str(DEFAULT_INT8_MODEL), held_out_bevs, None, every_condition(200))


def test_a_whole_roi_report_has_no_tracks(held_out_bevs):
    report = drift.measure_drift(
        str(DEFAULT_INT8_MODEL), str(DEFAULT_INT8_MODEL), held_out_bevs, None, every_condition(200)
    )
    assert report.tracks == {} and "tracks" not in json.loads(report.metadata()) and report.ok
