"""The int8 gate: enough held-out frames of every state and lighting, and a bound, not a lucky p99, that holds."""

import json
import subprocess
import sys

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime.quantization")

from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from siwnet.export import ExportError, drift, quantize  # noqa: E402
from siwnet.export.drift import Conditions, HeldOutFramesError, check_held_out, p99_upper_bound  # noqa: E402
from siwnet.synth.scene import LIGHTINGS, SURFACE_STATES  # noqa: E402


def every_condition(frames: int) -> Conditions:
    """Road states and lightings in turn, so every one has frames // 5 or frames // 3 of them."""
    return Conditions(
        tuple(SURFACE_STATES[i % 5] for i in range(frames)), tuple(LIGHTINGS[i % 3] for i in range(frames))
    )


def test_too_few_held_out_frames_are_refused_with_their_count():
    check_held_out(drift.MIN_HELDOUT_FRAMES, every_condition(drift.MIN_HELDOUT_FRAMES))
    with pytest.raises(HeldOutFramesError, match=r"held-out frames: 199 frames, the int8 gate needs at least 200"):
        check_held_out(199, every_condition(199))


def test_held_out_frames_must_show_every_state_and_lighting():
    no_dusk = every_condition(300)
    no_dusk = Conditions(
        no_dusk.road_states, tuple("sunny" if light == "dusk" else light for light in no_dusk.lightings)
    )
    with pytest.raises(HeldOutFramesError, match=r"too few frames of dusk 0 .* every road state and every lighting"):
        check_held_out(300, no_dusk)
    with pytest.raises(HeldOutFramesError, match=r"no metadata.jsonl says which road state and lighting"):
        check_held_out(300, None)


def test_the_bound_sees_what_a_lucky_p99_hides():
    """Two frames in 200 off by 0.05: the measured p99 (0.0015) keeps the limit, the bound for new frames does not."""
    difference = np.full(200, 0.001)
    difference[[17, 123]] = 0.05
    assert np.percentile(difference, 99) < drift.FRICTION_P99_LIMIT
    assert p99_upper_bound(difference) == pytest.approx(0.05)
    assert p99_upper_bound(difference) == p99_upper_bound(difference)  # seeded
    steady = np.linspace(0.0, 0.004, 300)
    assert np.percentile(steady, 99) <= p99_upper_bound(steady) <= steady.max()
    assert p99_upper_bound(np.array([0.001] * 199 + [np.nan])) == float("inf")


def offset_friction(model: onnx.ModelProto, offset: float, marked_only: bool) -> onnx.ModelProto:
    """A stand-in 'int8' model: the fp32 model with `offset` added to friction (on every frame, or only
    on frames whose first pixel's blue value is 255). Plain float arithmetic: it drifts the same on every CPU."""
    crafted = onnx.ModelProto()
    crafted.CopyFrom(model)
    graph = crafted.graph
    for node in graph.node:  # the fp32 friction keeps feeding whatever read it; only the output moves
        node.input[:] = ["friction_fp32" if name == "friction" else name for name in node.input]
        node.output[:] = ["friction_fp32" if name == "friction" else name for name in node.output]
    graph.initializer.extend(
        [
            numpy_helper.from_array(np.array([offset], np.float32), "crafted_offset"),
            numpy_helper.from_array(np.array([0, 0, 0], np.int64), "crafted_start"),
            numpy_helper.from_array(np.array([1, 1, 1], np.int64), "crafted_end"),
            numpy_helper.from_array(np.array([1, 2, 3], np.int64), "crafted_axes"),
            numpy_helper.from_array(np.array([-1], np.int64), "crafted_batch_shape"),
            numpy_helper.from_array(np.array([255], np.uint8), "crafted_mark"),
        ]
    )
    if marked_only:
        nodes = [
            helper.make_node("Slice", ["bev", "crafted_start", "crafted_end", "crafted_axes"], ["crafted_pixel"]),
            helper.make_node("Reshape", ["crafted_pixel", "crafted_batch_shape"], ["crafted_first"]),
            helper.make_node("Equal", ["crafted_first", "crafted_mark"], ["crafted_is_marked"]),
            helper.make_node("Cast", ["crafted_is_marked"], ["crafted_weight"], to=TensorProto.FLOAT),
            helper.make_node("Mul", ["crafted_weight", "crafted_offset"], ["crafted_shift"]),
        ]
    else:
        nodes = [helper.make_node("Identity", ["crafted_offset"], ["crafted_shift"])]
    nodes.append(helper.make_node("Add", ["friction_fp32", "crafted_shift"], ["friction"]))
    graph.node.extend(nodes)
    return crafted


@pytest.fixture(scope="module")
def fp32_model(repo_root):
    return onnx.load(str(repo_root / "models" / "siwnet-demo.onnx"))


@pytest.fixture(scope="module")
def held_out_bevs():
    """200 road-like textures (the self-test's generator), none marked: first blue value below 255."""
    from siwnet.runtime.known_answers import TextureSpec, known_inputs

    specs = [TextureSpec(seed, (90 + seed % 90, 100 + seed % 70, 110 + seed % 50), (30, 28, 26)) for seed in range(200)]
    bevs = known_inputs(specs, (324, 324, 3))
    bevs[:, 0, 0, 0] = np.minimum(bevs[:, 0, 0, 0], 254)
    return bevs


@pytest.mark.parametrize(
    "offset, marked_only, refused_by",
    [
        (0.012, False, "p99 |friction diff| 0.0120"),  # over the limit on every frame
        (0.05, True, "95% bound 0.0500"),  # within it on the measured p99, over it on the bound
    ],
)
@pytest.mark.slow
def test_the_gate_refuses_a_model_over_its_bound(fp32_model, held_out_bevs, offset, marked_only, refused_by):
    bevs = held_out_bevs.copy()
    if marked_only:
        bevs[[40, 160], 0, 0, 0] = 255
    crafted = offset_friction(fp32_model, offset, marked_only)
    with pytest.raises(ExportError, match="drifts from fp32, not written") as refused:
        quantize.pass_gate(crafted, fp32_model, bevs[:8], bevs, None, every_condition(len(bevs)))
    message = str(refused.value)
    assert refused_by in message and "on 200 held-out frames" in message
    if marked_only:  # the measured p99 alone would have passed it
        measured = float(message.split("p99 |friction diff| ")[1].split(",")[0])
        assert measured < drift.FRICTION_P99_LIMIT
    assert drift.DRIFT_KEY not in {p.key for p in crafted.metadata_props}


@pytest.mark.slow
def test_a_passing_model_carries_the_gates_figures(fp32_model, held_out_bevs):
    """The fp32 model against itself passes; its figures and their evidence go into the metadata."""
    model = onnx.ModelProto()
    model.CopyFrom(fp32_model)
    report = quantize.pass_gate(model, fp32_model, held_out_bevs[:8], held_out_bevs, None, every_condition(200))
    stamped = json.loads({p.key: p.value for p in model.metadata_props}[drift.DRIFT_KEY])
    assert stamped["frames"] == 200 and stamped["friction"] == pytest.approx(report.friction_p99, abs=1e-6)
    assert stamped["friction_bound"] >= stamped["friction"] and stamped["confidence"] == 0.95
    assert stamped["coverage"]["road_state"] == {state: 40 for state in SURFACE_STATES}
    assert set(stamped["coverage"]["lighting"]) == set(LIGHTINGS)


def test_int8_model_script_refuses_too_few_held_out_frames(repo_root, tmp_path, write_frames, small_camera_path):
    """deploy/int8_model.py (make demo-int8) refuses before quantising: exit 2, one line with the count, no file."""
    write_frames(tmp_path / "activation", 4)
    write_frames(tmp_path / "held-out", 12, seed=50)
    output = tmp_path / "int8.onnx"
    result = subprocess.run(
        [
            sys.executable,
            str(repo_root / "deploy" / "int8_model.py"),
            "--frames",
            str(tmp_path / "activation"),
            "--held-out",
            str(tmp_path / "held-out"),
            "--calib",
            str(small_camera_path),
            "-o",
            str(output),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 2 and not output.exists()
    assert "12 frames, the int8 gate needs at least 200" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_the_pixel_stem_is_the_fp32_network_in_float(fp32_model, held_out_bevs):
    """Normalisation folded into the stem and its padding moved into the preprocessing (with
    the mean pixel): in float this is the fp32 model itself, borders included, before any
    quantisation."""
    from siwnet.export.graph_chain import chain
    from siwnet.export.onnx_export import NETWORK_INPUT, NETWORK_OUTPUTS, run_onnx
    from siwnet.export.pixel_stem import pixel_network, pixel_preprocessing, stem_padding
    from siwnet.model_contract import INPUT_NAME, OUTPUT_NAMES

    extractor = onnx.utils.Extractor(onnx.shape_inference.infer_shapes(fp32_model))
    pre = extractor.extract_model([INPUT_NAME], [NETWORK_INPUT])
    network = extractor.extract_model([NETWORK_INPUT], list(NETWORK_OUTPUTS))
    post = extractor.extract_model(list(NETWORK_OUTPUTS), list(OUTPUT_NAMES))
    folded = chain(
        [
            ("preprocess/", pixel_preprocessing(pre, stem_padding(network))),
            ("network/", pixel_network(network, pre)),
            ("interval/", post),
        ]
    )
    bright = np.full((2, 324, 324, 3), 255, np.uint8)
    bright[1, :, :4] = 0  # a dark edge, where the padding meets the picture
    bevs = np.concatenate([held_out_bevs[:6], np.zeros((1, 324, 324, 3), np.uint8), bright])
    ours, reference = run_onnx(folded, bevs), run_onnx(fp32_model, bevs)
    for name in OUTPUT_NAMES:
        np.testing.assert_allclose(ours[name], reference[name], atol=2e-5, err_msg=name)
    # The same fold with the stem padding zero pixels (black, not the mean) differs at the border:
    # the comparison above can see a wrong padding.
    black_padded = pixel_network(network, pre)
    stem = next(n for n in black_padded.graph.node if n.op_type == "Conv" and n.input[0] == NETWORK_INPUT)
    next(a for a in stem.attribute if a.name == "pads").ints[:] = [3, 3, 3, 3]
    for axis in (2, 3):
        black_padded.graph.input[0].type.tensor_type.shape.dim[axis].dim_value = 324
    wrong = run_onnx(
        chain([("preprocess/", pixel_preprocessing(pre, 0)), ("network/", black_padded), ("interval/", post)]), bevs
    )
    assert np.max(np.abs(wrong["friction"] - reference["friction"])) > 1e-3


def test_the_bundled_int8_model_takes_pixel_codes_and_its_kernels_keep_its_arithmetic(repo_root):
    """The shipped model: input codes are the BEV's pixels (0 ... 255, all eight bits), its stem's
    weights uint8 (U8U8), and onnxruntime's int8 kernels here (every optimisation on) within 2e-3 of
    its QDQ arithmetic (every optimisation off); measured: at most 7.5e-4 on 308 frames."""
    import onnxruntime as ort

    from siwnet.calibration.reading import load_calibration
    from siwnet.export.activation_frames import load_frames

    model = onnx.load(str(repo_root / "models" / "siwnet-demo-int8.onnx"))
    bevs = load_frames(repo_root / "examples" / "labels.csv", load_calibration(repo_root / "examples" / "camera.yaml"))[
        0
    ]
    initializers = {t.name: t for t in model.graph.initializer}
    quantize_input = next(n for n in model.graph.node if n.op_type == "QuantizeLinear" and n.input[0] == "x")
    scale, zero_point = (numpy_helper.to_array(initializers[name]) for name in quantize_input.input[1:3])
    assert float(scale) == 1.0 and int(zero_point) == 0 and zero_point.dtype == np.uint8
    producers = {out: n for n in model.graph.node for out in n.output}
    pixels = next(
        n for n in model.graph.node if n.op_type == "DequantizeLinear" and n.input[0] == quantize_input.output[0]
    )
    stem = next(n for n in model.graph.node if n.op_type == "Conv" and n.input[0] == pixels.output[0])
    assert initializers[producers[stem.input[1]].input[0]].data_type == TensorProto.UINT8
    # One zero point for all the stem's channels: onnxruntime 1.15 ... 1.26 refuse a U8U8 QLinearConv otherwise.
    weight_zero_points = numpy_helper.to_array(initializers[producers[stem.input[1]].input[2]])
    assert len(set(np.ravel(weight_zero_points).tolist())) == 1

    def outputs(level):
        options = ort.SessionOptions()
        options.graph_optimization_level = level
        session = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
        return dict(zip(("friction", "sigma", "lower", "upper"), session.run(None, {"bev": bevs})))

    kernels = outputs(ort.GraphOptimizationLevel.ORT_ENABLE_ALL)
    arithmetic = outputs(ort.GraphOptimizationLevel.ORT_DISABLE_ALL)
    for name in kernels:
        assert np.max(np.abs(kernels[name] - arithmetic[name])) <= 2e-3, name
