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
    whole_roi = message.split("; left track")[0]
    assert "p99 |friction diff| 0.0000" in whole_roi and "upper 0.0000" in whole_roi  # alone, they would pass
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


def test_the_consistency_term_makes_the_track_heads_indifferent_to_int8_rounding():
    """Columns whose int8 copy moves features the labels do not depend on: a head trained with the
    consistency term moves far less between the two copies of new frames, and fits the labels as well."""
    torch = pytest.importorskip("torch")
    from siwnet.training.track_head import TrackHeads, predict, train_point, train_sigma

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    weights = np.zeros((2, 11))
    weights[0, 2:4], weights[1, 7:9] = 0.5, 0.5

    def frames(count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        columns = rng.uniform(0.0, 1.0, (count, 512, 11)).astype(np.float32)
        target = np.stack([columns[:, :8, 2:4].mean(axis=(1, 2)), columns[:, :8, 7:9].mean(axis=(1, 2))], axis=1)
        rounding = rng.normal(0.0, 0.3, (count, 512, 11)).astype(np.float32)
        rounding[:, :8] = 0.0  # the int8 copy moves only what the labels do not depend on
        return columns, columns + rounding, target

    train, test = frames(300), frames(100)
    moved, moved_sigma, error = {}, {}, {}
    for weight in (0.0, 50.0):
        torch.manual_seed(0)
        heads = TrackHeads(weights)
        train_point(heads, train[0], train[2], quantised=train[1], consistency=weight)
        train_sigma(heads, train[0], train[2], quantised=train[1], consistency=weight)
        (friction, sigma), (friction_int8, sigma_int8) = predict(heads, test[0]), predict(heads, test[1])
        moved[weight] = float(np.percentile(np.abs(friction - friction_int8), 99))
        moved_sigma[weight] = float(np.percentile(np.abs(sigma - sigma_int8), 99))
        error[weight] = float(np.mean(np.abs(friction - test[2])))
    assert moved[50.0] < 0.5 * moved[0.0] and moved_sigma[50.0] < 0.75 * moved_sigma[0.0]
    assert error[50.0] <= error[0.0] + 0.01


@pytest.mark.slow
def test_the_int8_tracks_model_is_the_int8_export_of_the_same_network(tracks_int8_model, activation_textures):
    """Its whole-ROI outputs are bit for bit those of the int8 model the export's recipe makes of the plain
    fp32 model from the same frames; its track outputs follow, and its known answers cover all twelve."""
    from siwnet.model_contract import OUTPUT_NAMES, QUANTIZATION_KEY, TRACK_OUTPUT_NAMES
    from siwnet.models import DEFAULT_MODEL
    from siwnet.runtime.known_answers import KNOWN_ANSWERS_KEY
    from siwnet.runtime.session import SessionSettings, open_session

    path, model = tracks_int8_model
    plain = quantize.requantize_contract_model(onnx.load(str(DEFAULT_MODEL)), activation_textures)
    names = [*OUTPUT_NAMES, *TRACK_OUTPUT_NAMES]
    assert [o.name for o in model.graph.output] == names
    session = open_session(str(path), SessionSettings(intra_op_threads=2))
    bevs = activation_textures[::6]
    ours = dict(zip(names, session.run(names, {"bev": bevs})))
    theirs = open_session(plain.SerializeToString(), SessionSettings(intra_op_threads=2)).run(
        list(OUTPUT_NAMES), {"bev": bevs}
    )
    for name, values in zip(OUTPUT_NAMES, theirs):
        assert np.array_equal(ours[name], values), name
    for track in ("left", "right"):
        lower, friction, upper = (ours[f"{n}_{track}"] for n in ("lower", "friction", "upper"))
        assert np.all((lower >= 0) & (lower <= friction) & (friction <= upper) & (upper <= 1))
    metadata = {p.key: p.value for p in model.metadata_props}
    assert metadata[QUANTIZATION_KEY] == quantize.QUANTIZATION
    assert set(json.loads(metadata[KNOWN_ANSWERS_KEY])["outputs"]) == set(names)
    # Picture-quality bands carry over from the fp32 model: an int8 build never drops the widening.
    from siwnet.picture_quality import PICTURE_BANDS_KEY

    bands = {p.key: p.value for p in onnx.load(str(DEFAULT_MODEL)).metadata_props}[PICTURE_BANDS_KEY]
    assert {p.key: p.value for p in plain.metadata_props}[PICTURE_BANDS_KEY] == bands == metadata[PICTURE_BANDS_KEY]


def test_requantize_refuses_a_model_without_tracks(repo_root):
    from siwnet.export.track_int8 import requantize_tracks_model

    with pytest.raises(ExportError, match="not a per-track model"):
        requantize_tracks_model(onnx.load(str(repo_root / "models" / "siwnet-demo.onnx")), np.zeros((1, 324, 324, 3)))
    with pytest.raises(ExportError, match="not an fp32 SIWNet model"):
        requantize_tracks_model(onnx.load(str(DEFAULT_INT8_MODEL)), np.zeros((1, 324, 324, 3)))
