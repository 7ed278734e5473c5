"""INT8 export: contract, float preprocessing and interval, drift check enforced, broken calibration refused."""

import contextlib
import io
import json
import re

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime.quantization")

from siwnet.calibration.reading import load_calibration  # noqa: E402
from siwnet.calibration.warp import BevWarp  # noqa: E402
from siwnet.commands.export import main as export_main  # noqa: E402
from siwnet.export import ExportError, drift, onnx_export, quantize  # noqa: E402
from siwnet.export.activation_frames import (  # noqa: E402
    MAX_ACTIVATION_FRAMES,
    MAX_HOLDOUT_FRAMES,
    load_activation_frames,
    split_indices,
)
from siwnet.model_contract import (  # noqa: E402
    friction_from_grip,
    read_contract,
)
from siwnet.runtime.known_answers import GRAPH_SHA256_KEY, KNOWN_ANSWERS_KEY, graph_sha256  # noqa: E402
from siwnet.training.checkpoint import Checkpoint, load_checkpoint, save_checkpoint  # noqa: E402

FRAMES = 16
RIDGE = 10.0
# Largest |int8 kernels - QDQ arithmetic| of any output: measured 6.7e-4 for the bundled model on
# 100 synthetic frames and up to 4e-4 for this file's models here (AVX-512 VNNI); about 3x that.
KERNEL_TOLERANCE = 2e-3


def road_frame(rng, size):
    """A road-like frame: grey asphalt grain at three scales, a lane marking, a bright
    (snow-like) cover of random extent. Returns (BGR uint8, grip): more cover, less grip."""
    width, height = size
    cover = rng.uniform(0, 1)
    grey = np.full((height, width), rng.uniform(70, 110), np.float32)
    for cell, amplitude in ((3, 12), (12, 10), (48, 8)):
        grain = rng.normal(0, 1, (height // cell + 2, width // cell + 2)).astype(np.float32)
        grey += amplitude * cv2.resize(grain, (width, height), interpolation=cv2.INTER_CUBIC)[:height, :width]
    snow = cv2.resize(rng.uniform(0, 1, (6, 8)).astype(np.float32), (width, height), interpolation=cv2.INTER_CUBIC)
    grey = np.where(snow < cover, 210 + 0.3 * (grey - 90), grey)
    grey[:, width // 2 - 6 : width // 2 + 6] += 90
    bgr = np.clip(grey[..., None] * rng.uniform(0.92, 1.08, 3), 0, 255).astype(np.uint8)
    return bgr, round(0.82 - 0.6 * cover, 3)


@pytest.fixture(scope="module")
def road_data(tmp_path_factory, small_camera_path):
    """A labelled folder of 480x288 road frames of the small camera: (labels CSV, calibration)."""
    calibration = load_calibration(small_camera_path)
    folder = tmp_path_factory.mktemp("activation-frames")
    rng = np.random.default_rng(11)
    rows = []
    for index in range(FRAMES):
        frame, grip = road_frame(rng, (calibration.image_width, calibration.image_height))
        cv2.imwrite(str(folder / f"frame{index:02d}.png"), frame)
        rows.append(f"frame{index:02d}.png,{grip}")
    (folder / "labels.csv").write_text("\n".join(rows) + "\n")
    return folder / "labels.csv", calibration


@pytest.fixture(scope="module")
def held_out_data(tmp_path_factory):
    """`siwnet synth` frames for the int8 gate, drawn at the small camera's 480x288 (the bundled
    camera scaled), so the small camera's warp makes road BEVs of them: 240 independent frames
    (every road state and lighting, its metadata.jsonl says which): the labels CSV."""
    from siwnet.commands.main import main as siwnet_main

    folder = tmp_path_factory.mktemp("held-out") / "synth"
    assert (
        siwnet_main(
            [
                "synth",
                "--out",
                str(folder),
                "--size",
                "480x288",
                "--count",
                "240",
                "--seed",
                "5",
                "--drive-frames",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    return folder / "labels.csv"


@pytest.fixture(scope="module")
def held_out_split(road_data, held_out_data):
    """The road frames as activation frames, the synthetic ones held out, as `siwnet export` loads them."""
    csv_path, calibration = road_data
    return load_activation_frames(csv_path, calibration, held_out_data)


@pytest.fixture(scope="module")
def trained_checkpoint(road_data, checkpoint_path, tmp_path_factory):
    """The random fixture network with its point head fitted to the road frames' labels
    (ridge regression on the backbone's features: a model whose friction follows the data)."""
    csv_path, calibration = road_data
    checkpoint = load_checkpoint(checkpoint_path)
    model = checkpoint.model()
    warp = BevWarp(calibration)
    lines = csv_path.read_text().split()
    bevs = np.stack([warp.warp(cv2.imread(str(csv_path.parent / line.split(",")[0]))) for line in lines])
    target = torch.tensor([friction_from_grip(float(line.split(",")[1])) for line in lines], dtype=torch.float64)
    deployed = onnx_export.DeployedSIWNet(model, checkpoint.mean, checkpoint.std)
    with torch.no_grad():
        rgb = torch.from_numpy(bevs).flip(3).permute(0, 3, 1, 2).float()
        features = model.features(rgb * deployed.pixel_scale + deployed.pixel_offset).double()
        logit = torch.logit(target.clamp(0.02, 0.98))
        centred, mean_logit = features - features.mean(0), logit.mean()
        # The ridge keeps the weights small, as training does; an exact fit of 16 frames
        # by 512 features would amplify any feature noise, quantisation's included.
        ridge = centred.T @ centred + RIDGE * torch.eye(features.shape[1], dtype=torch.float64)
        weight = torch.linalg.solve(ridge, centred.T @ (logit - mean_logit))
        state = dict(model.state_dict())
        state["regressor.0.weight"] = weight[None].float()
        state["regressor.0.bias"] = (mean_logit - weight @ features.mean(0)).reshape(1).float()
    path = tmp_path_factory.mktemp("trained") / "trained.pt"
    save_checkpoint(Checkpoint(state, checkpoint.mean, checkpoint.std, "road frames of the int8 test"), path)
    return path


@pytest.fixture(scope="module", autouse=True)
def traced_once():
    """The float graphs are a pure function of the weights and the interval settings:
    tracing them once per checkpoint keeps this file fast (tracing is most of an export)."""
    traced = {}
    original = quantize.float_parts

    def float_parts(checkpoint, interval_level, sigma_scale):
        key = (checkpoint.weights_sha256(), interval_level, sigma_scale)
        if key not in traced:
            traced[key] = original(checkpoint, interval_level, sigma_scale)
        return traced[key]

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(quantize, "float_parts", float_parts)
        yield


@pytest.fixture(scope="module")
def fp32_model(trained_checkpoint):
    """What `siwnet export` writes for the trained checkpoint."""
    return onnx_export.build_model(load_checkpoint(trained_checkpoint))[0]


@pytest.fixture(scope="module")
def int8_export(trained_checkpoint, road_data, held_out_data, small_camera_path, tmp_path_factory):
    csv_path, _ = road_data
    output = tmp_path_factory.mktemp("int8") / "model-int8.onnx"
    code = export_main(
        [
            str(trained_checkpoint),
            "--quantize",
            "--activation-frames",
            str(csv_path),
            "--held-out-frames",
            str(held_out_data),
            "--calib",
            str(small_camera_path),
            "-o",
            str(output),
        ]
    )
    return code, output


@pytest.mark.slow
def test_trained_checkpoint_follows_its_labels(fp32_model, road_data):
    """Guards the fixture: a model whose friction spreads with the labels makes the drift figures mean something."""
    csv_path, calibration = road_data
    split = load_activation_frames(csv_path, calibration)
    friction = onnx_export.run_onnx(fp32_model, split.holdout_bevs)["friction"]
    assert np.std(friction) > 0.05
    assert np.corrcoef(friction, split.holdout_friction)[0, 1] > 0.8


@pytest.mark.slow
def test_int8_export_keeps_the_contract(int8_export):
    code, path = int8_export
    assert code == 0 and path.is_file()
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    contract = read_contract(session, str(path))  # raises on any contract violation
    assert contract.quantization == "int8-qdq"
    assert contract.interval_level == pytest.approx(0.9)
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    assert {i.name: i.type.tensor_type.elem_type for i in model.graph.input} == {"bev": onnx.TensorProto.UINT8}
    assert [o.name for o in model.graph.output] == ["friction", "sigma", "lower", "upper"]
    assert model.graph.input[0].type.tensor_type.shape.dim[0].dim_param == "N"


@pytest.mark.slow
def test_only_the_backbone_is_quantised(int8_export):
    """Preprocessing runs in float up to the first QuantizeLinear; the heads and the interval layer have none."""
    _, path = int8_export
    nodes = onnx.load(str(path)).graph.node
    ops = [n.op_type for n in nodes]
    preprocess = [n for n in nodes if n.name.startswith("preprocess/")]
    # No flip (the stem takes BGR) and no normalisation (folded into the stem): pixels padded with the mean.
    assert [n.op_type for n in preprocess] == ["Transpose", "Cast", "Sub", "Pad", "Add"]
    first_quantize = nodes[ops.index("QuantizeLinear")]
    assert first_quantize.input[0] == preprocess[-1].output[0] == "x"  # float up to the network's input
    assert ops.count("QuantizeLinear") > 10
    interval = [n for n in nodes if n.name.startswith("interval/")]
    assert interval and not {"QuantizeLinear", "DequantizeLinear"} & {n.op_type for n in interval}
    producers = {out: n.op_type for n in nodes for out in n.output}
    network_convs = [n for n in nodes if n.op_type == "Conv" and n.name.startswith("network/")]
    # Every convolution of the network reads dequantised int8 weights; the heads read float ones.
    assert len(network_convs) == 12 and all(producers.get(n.input[1]) == "DequantizeLinear" for n in network_convs)
    heads = [n for n in nodes if n.op_type == "Gemm"]
    assert len(heads) == 4 and all(producers.get(n.input[1]) != "DequantizeLinear" for n in heads)


@pytest.mark.slow
def test_int8_agrees_with_fp32_on_frames_it_was_not_calibrated_on(int8_export, fp32_model, small_camera_path):
    _, path = int8_export
    calibration = load_calibration(small_camera_path)
    warp = BevWarp(calibration)
    rng = np.random.default_rng(99)
    bevs = np.stack([warp.warp(road_frame(rng, (480, 288))[0]) for _ in range(6)])
    ours, reference = onnx_export.run_onnx(path, bevs), onnx_export.run_onnx(fp32_model, bevs)
    assert np.max(np.abs(ours["friction"] - reference["friction"])) <= drift.FRICTION_P99_LIMIT
    for name in ("lower", "upper"):
        assert np.max(np.abs(ours[name] - reference[name])) <= drift.BOUND_P99_LIMIT
    assert np.all(ours["lower"] <= ours["friction"]) and np.all(ours["friction"] <= ours["upper"])


@pytest.mark.slow
def test_the_fp32_reference_of_the_drift_check_is_the_exported_model(trained_checkpoint, fp32_model):
    checkpoint = load_checkpoint(trained_checkpoint)
    pre, network, post = quantize.float_parts(checkpoint, 0.9, 1.0)
    chained = quantize.contract_model(checkpoint, pre, network, post, 0.9, 1.0, "none")
    exported = fp32_model
    bevs = onnx_export.parity_images()
    ours, reference = onnx_export.run_onnx(chained, bevs), onnx_export.run_onnx(exported, bevs)
    for name in ("friction", "sigma", "lower", "upper"):
        np.testing.assert_allclose(ours[name], reference[name], atol=1e-5)
    assert {p.key: p.value for p in chained.metadata_props} == {p.key: p.value for p in exported.metadata_props}


@pytest.mark.slow
def test_drift_check_refuses_a_model_calibrated_on_black_frames(trained_checkpoint, held_out_split, tmp_path):
    """Calibrated on black BEVs, the activation ranges are far too narrow for road frames:
    the drift on real held-out frames must exceed the limits and nothing may be written."""
    split = held_out_split
    black = np.zeros((4, 324, 324, 3), np.uint8)
    output = tmp_path / "refused.onnx"
    with pytest.raises(ExportError) as refused:
        quantize.export_int8(
            load_checkpoint(trained_checkpoint),
            output,
            black,
            split.holdout_bevs,
            split.holdout_friction,
            holdout_conditions=split.holdout_conditions,
        )
    message = str(refused.value)
    assert "not written" in message and "p99 |friction diff|" in message and "MAE" in message
    assert not output.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_cli_refuses_with_the_figures_when_the_limits_are_missed(
    trained_checkpoint, road_data, held_out_data, small_camera_path, tmp_path, capsys, monkeypatch
):
    """The same export as the good one, held to a limit no int8 model meets: exit 2, figures, no file."""
    csv_path, _ = road_data
    monkeypatch.setattr(drift, "FRICTION_P99_LIMIT", 1e-9)
    output = tmp_path / "model-int8.onnx"
    code = export_main(
        [
            str(trained_checkpoint),
            "--quantize",
            "--activation-frames",
            str(csv_path),
            "--held-out-frames",
            str(held_out_data),
            "--calib",
            str(small_camera_path),
            "-o",
            str(output),
        ]
    )
    error = capsys.readouterr().err
    assert code == 2 and not output.exists()
    assert "drifts from fp32" in error and "held-out frames" in error and "MAE" in error
    assert len(error.strip().splitlines()) == 1


@pytest.mark.slow
def test_cli_refuses_too_few_held_out_frames_before_quantising(
    trained_checkpoint, road_data, small_camera_path, tmp_path, capsys
):
    """A quarter of 16 frames held out, 4, cannot bound the drift on new frames: exit 2, the count, one line,
    no file."""
    csv_path, _ = road_data
    output = tmp_path / "model-int8.onnx"
    code = export_main(
        [
            str(trained_checkpoint),
            "--quantize",
            "--activation-frames",
            str(csv_path),
            "--calib",
            str(small_camera_path),
            "-o",
            str(output),
        ]
    )
    error = capsys.readouterr().err
    assert code == 2 and not output.exists()
    assert "4 frames, the int8 gate needs at least 200" in error and "--held-out-frames" in error
    assert len(error.strip().splitlines()) == 1


@pytest.mark.slow
def test_cli_refuses_a_folder_of_black_frames(trained_checkpoint, tmp_path, capsys):
    folder = tmp_path / "black"
    folder.mkdir()
    for index in range(8):
        # Each its own level of near-black: copies of one frame would be refused as copies first.
        cv2.imwrite(str(folder / f"black{index}.png"), np.full((324, 324, 3), index, np.uint8))
    output = tmp_path / "model-int8.onnx"
    code = export_main([str(trained_checkpoint), "--quantize", "--activation-frames", str(folder), "-o", str(output)])
    error = capsys.readouterr().err
    assert code == 2 and not output.exists()
    assert "blank" in error and "road frames" in error and len(error.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "argv_tail, expected",
    [
        (["--quantize"], "go together"),
        (["--activation-frames", "somewhere"], "go together"),
    ],
)
@pytest.mark.slow
def test_cli_needs_both_int8_options(trained_checkpoint, tmp_path, capsys, argv_tail, expected):
    with pytest.raises(SystemExit) as exit_:
        export_main([str(trained_checkpoint), "-o", str(tmp_path / "m.onnx"), *argv_tail])
    assert exit_.value.code == 2 and expected in capsys.readouterr().err


@pytest.mark.slow
def test_cli_names_missing_activation_frames(trained_checkpoint, tmp_path, capsys):
    code = export_main(
        [
            str(trained_checkpoint),
            "--quantize",
            "--activation-frames",
            str(tmp_path / "absent"),
            "-o",
            str(tmp_path / "m.onnx"),
        ]
    )
    error = capsys.readouterr().err
    assert code == 2 and "absent" in error and "no such labels CSV or image folder" in error


def test_folder_without_labels_skips_the_mae_check(road_data, small_camera_path):
    csv_path, calibration = road_data
    split = load_activation_frames(csv_path.parent, calibration)
    assert split.holdout_friction is None
    report = drift.DriftReport(400, 0.001, 0.002, 0.003, 0.004, None, None, 0.002, 0.005)
    assert report.ok and "MAE change not checked" in report.describe()


def test_split_is_seeded_disjoint_and_capped():
    calibration, holdout = split_indices(4000)
    assert not set(calibration) & set(holdout)
    assert len(holdout) == MAX_HOLDOUT_FRAMES and len(calibration) == MAX_ACTIVATION_FRAMES
    again = split_indices(4000)
    assert np.array_equal(again[0], calibration) and np.array_equal(again[1], holdout)
    assert [len(part) for part in split_indices(2)] == [1, 1]
    with pytest.raises(ExportError):
        split_indices(1)


@pytest.mark.parametrize("change, ok", [(0.004, True), (-0.006, False)])
def test_mae_limit(change, ok):
    report = drift.DriftReport(400, 0.001, 0.001, 0.001, 0.001, 0.1, 0.1 + change, 0.002, 0.002)
    assert report.ok is ok


@pytest.mark.slow
def test_siwnet_infer_int8_runs_the_bundled_int8_model(
    int8_export, road_data, small_camera_path, tmp_path, monkeypatch
):
    from siwnet.commands import model_choice
    from siwnet.commands.infer import main as infer_main

    _, path = int8_export
    csv_path, _ = road_data
    monkeypatch.setattr(model_choice, "DEFAULT_INT8_MODEL", path)
    monkeypatch.setattr(model_choice, "DEFAULT_MODEL", tmp_path / "no-fp32-model.onnx")
    frame = csv_path.parent / "frame00.png"
    output = tmp_path / "out.csv"
    code = infer_main([str(frame), "--int8", "--calib", str(small_camera_path), "-o", str(output), "-q"])
    rows = output.read_text().splitlines()
    assert code == 0 and rows[0].startswith("image,status,friction")
    cells = rows[1].split(",")
    assert cells[1] == "ok" and 0.0 <= float(cells[4]) <= float(cells[2]) <= float(cells[5]) <= 1.0


def test_siwnet_infer_int8_says_when_the_int8_model_is_missing(tmp_path, monkeypatch, capsys):
    from siwnet.commands import model_choice
    from siwnet.commands.infer import main as infer_main

    monkeypatch.setattr(model_choice, "DEFAULT_INT8_MODEL", tmp_path / "absent-int8.onnx")
    image = tmp_path / "frame.png"
    cv2.imwrite(str(image), np.zeros((8, 8, 3), np.uint8))
    assert infer_main([str(image), "--int8"]) == 2
    error = capsys.readouterr().err
    assert "int8 model" in error and "absent-int8.onnx" in error and "--model" in error
    with pytest.raises(SystemExit):
        infer_main([str(image), "--int8", "--model", str(tmp_path / "m.onnx")])


@pytest.fixture(scope="module")
def s8s8_export(trained_checkpoint, road_data, held_out_data, small_camera_path, tmp_path_factory):
    """`siwnet export --quantize --activations int8`: (exit code, path, stderr) for the trained checkpoint."""
    csv_path, _ = road_data
    output = tmp_path_factory.mktemp("s8s8") / "model-s8s8.onnx"
    errors = io.StringIO()
    with contextlib.redirect_stderr(errors):
        code = export_main(
            [
                str(trained_checkpoint),
                "--quantize",
                "--activations",
                "int8",
                "--activation-frames",
                str(csv_path),
                "--held-out-frames",
                str(held_out_data),
                "--calib",
                str(small_camera_path),
                "-o",
                str(output),
            ]
        )
    return code, output, errors.getvalue()


@pytest.fixture(scope="module")
def s8s8_models(trained_checkpoint, road_data, fp32_model):
    """The S8S8 model built as the export builds it (no drift gate), and the same made from the
    exported fp32 model by requantize_contract_model; with the held-out BEVs."""
    csv_path, calibration = road_data
    split = load_activation_frames(csv_path, calibration)
    recipe = quantize.Recipe(activations="int8")
    _, built = quantize.build_int8_models(load_checkpoint(trained_checkpoint), split.activation_bevs, recipe=recipe)
    requantized = quantize.requantize_contract_model(fp32_model, split.activation_bevs, recipe)
    return built, requantized, split.holdout_bevs


def activation_types(model) -> set[int]:
    """The element types of the QuantizeLinear nodes' zero points: the activations' type."""
    model = model if isinstance(model, onnx.ModelProto) else onnx.load(str(model))
    initializers = {i.name: i for i in model.graph.initializer}
    return {initializers[n.input[2]].data_type for n in model.graph.node if n.op_type == "QuantizeLinear"}


def reference_outputs(model: onnx.ModelProto, bevs: np.ndarray) -> dict[str, np.ndarray]:
    """The model's outputs with every graph optimisation off: QuantizeLinear and DequantizeLinear
    run as the float arithmetic they define, so no CPU's int8 kernels (nor their saturation) enter."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    session = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    return dict(zip(("friction", "sigma", "lower", "upper"), session.run(None, {"bev": bevs})))


@pytest.mark.slow
def test_s8s8_export_is_held_to_the_same_drift_gate(s8s8_export, fp32_model, small_camera_path):
    code, path, errors = s8s8_export
    assert code == 0 and path.is_file(), errors
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert read_contract(session, str(path)).quantization == "int8-qdq-s8s8"
    assert activation_types(path) == {onnx.TensorProto.INT8}
    warp = BevWarp(load_calibration(small_camera_path))
    rng = np.random.default_rng(99)
    bevs = np.stack([warp.warp(road_frame(rng, (480, 288))[0]) for _ in range(6)])
    ours, reference = onnx_export.run_onnx(path, bevs), onnx_export.run_onnx(fp32_model, bevs)
    assert np.max(np.abs(ours["friction"] - reference["friction"])) <= drift.FRICTION_P99_LIMIT
    for name in ("lower", "upper"):
        assert np.max(np.abs(ours[name] - reference[name])) <= drift.BOUND_P99_LIMIT


@pytest.mark.slow
def test_s8s8_model_keeps_the_limits_in_its_own_arithmetic(s8s8_models, fp32_model):
    """Where this CPU's kernels saturate, the model itself is still checked: its QDQ arithmetic,
    run without int8 kernels, stays within the drift limits of fp32 on the held-out frames."""
    built, _, holdout = s8s8_models
    assert activation_types(built) == {onnx.TensorProto.INT8}
    assert {p.key: p.value for p in built.metadata_props}["siwnet.quantization"] == "int8-qdq-s8s8"
    ours, reference = reference_outputs(built, holdout), onnx_export.run_onnx(fp32_model, holdout)
    assert np.percentile(np.abs(ours["friction"] - reference["friction"]), 99) <= drift.FRICTION_P99_LIMIT
    for name in ("lower", "upper"):
        assert np.percentile(np.abs(ours[name] - reference[name]), 99) <= drift.BOUND_P99_LIMIT


@pytest.mark.slow
def test_requantized_fp32_model_equals_the_exported_int8_model(s8s8_models, fp32_model):
    """The int8 model made from an fp32 model file (deploy/int8_model.py) is the export's own."""
    built, requantized, holdout = s8s8_models
    onnx.checker.check_model(requantized, full_check=True)
    expected = {p.key: p.value for p in fp32_model.metadata_props} | {"siwnet.quantization": "int8-qdq-s8s8"}
    found = {p.key: p.value for p in requantized.metadata_props}
    # Its own self-test on top: the fp32 model's answers on its three textures, and its graph's hash.
    assert len(json.loads(found.pop(KNOWN_ANSWERS_KEY))["textures"]) == 3
    assert found.pop(GRAPH_SHA256_KEY) == graph_sha256(requantized.SerializeToString())
    assert found == expected
    assert built.ir_version == requantized.ir_version == 8  # opset 18's own, what onnxruntime 1.15 opens
    assert activation_types(requantized) == {onnx.TensorProto.INT8}
    ours, theirs = reference_outputs(requantized, holdout), reference_outputs(built, holdout)
    for name in ("friction", "sigma", "lower", "upper"):
        np.testing.assert_allclose(ours[name], theirs[name], atol=1e-5)


@pytest.mark.slow
def test_the_default_export_keeps_uint8_activations(int8_export):
    _, path = int8_export
    assert activation_types(path) == {onnx.TensorProto.UINT8}


def stem_weight_type(model: onnx.ModelProto) -> int:
    """The element type of the stem convolution's quantised weights."""
    producers = {out: n for n in model.graph.node for out in n.output}
    stem = next(
        n
        for n in model.graph.node
        if n.op_type == "Conv"
        and producers[n.input[0]].op_type == "DequantizeLinear"
        and producers[producers[n.input[0]].input[0]].input[0] == "x"
    )
    initializers = {i.name: i for i in model.graph.initializer}
    return initializers[producers[stem.input[1]].input[0]].data_type


def network_input_codes(model: onnx.ModelProto, bevs: np.ndarray) -> np.ndarray:
    """The quantised codes of the network's input `x` for these BEVs, as the model's own
    QuantizeLinear computes them (its scale and zero point, round half to even, saturate)."""
    node = next(n for n in model.graph.node if n.op_type == "QuantizeLinear" and n.input[0] == "x")
    initializers = {i.name: onnx.numpy_helper.to_array(i) for i in model.graph.initializer}
    scale, zero_point = initializers[node.input[1]], initializers[node.input[2]]
    import onnxruntime as ort

    front = onnx.utils.Extractor(onnx.shape_inference.infer_shapes(model)).extract_model(["bev"], ["x"])
    x = ort.InferenceSession(front.SerializeToString(), providers=["CPUExecutionProvider"]).run(None, {"bev": bevs})[0]
    info = np.iinfo(zero_point.dtype)
    return np.clip(np.rint(x / scale) + zero_point.astype(np.int64), info.min, info.max)


@pytest.mark.parametrize("which", ["uint8", "int8"])
@pytest.mark.slow
def test_int8_kernels_compute_the_models_own_arithmetic_on_this_cpu(which, int8_export, s8s8_export, road_data):
    """The int8 kernels (every optimisation on) give what the QDQ graph defines (every
    optimisation off: dequantise + float convolution) within KERNEL_TOLERANCE. The network's
    input codes are the pixel values themselves, 0 ... 255 (minus 128 as int8), and the
    uint8 model's stem is U8U8, whose x86 kernels sum pairs in 32 bits on every CPU class."""
    path = (int8_export if which == "uint8" else s8s8_export)[1]
    model = onnx.load(str(path))
    csv_path, calibration = road_data
    holdout = load_activation_frames(csv_path, calibration).holdout_bevs
    every_value = (np.arange(324 * 324 * 3) % 256).astype(np.uint8).reshape(324, 324, 3)
    extremes = np.stack([np.zeros((324, 324, 3), np.uint8), np.full((324, 324, 3), 255, np.uint8), every_value])
    bevs = np.concatenate([holdout, extremes])
    codes = network_input_codes(model, bevs)[:, :, 3:-3, 3:-3]  # inside the stem's padding
    expected = bevs.transpose(0, 3, 1, 2).astype(np.int64) - (0 if which == "uint8" else 128)
    assert np.array_equal(codes, expected)
    assert (codes.min(), codes.max()) == ((0, 255) if which == "uint8" else (-128, 127))
    if which == "uint8":
        assert stem_weight_type(model) == onnx.TensorProto.UINT8
    kernels, reference = onnx_export.run_onnx(model, bevs), reference_outputs(model, bevs)
    for name in ("friction", "sigma", "lower", "upper"):
        assert np.max(np.abs(kernels[name] - reference[name])) <= KERNEL_TOLERANCE, name


@pytest.mark.slow
def test_cli_activations_needs_int8(trained_checkpoint, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        export_main([str(trained_checkpoint), "-o", str(tmp_path / "m.onnx"), "--activations", "int8"])
    assert exit_.value.code == 2 and "needs --quantize" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        export_main(
            [
                str(trained_checkpoint),
                "-o",
                str(tmp_path / "m.onnx"),
                "--quantize",
                "--activation-frames",
                "x",
                "--activations",
                "int4",
            ]
        )
    assert exit_.value.code == 2 and "invalid choice: 'int4'" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()


def test_arm64_smoke_holds_int8_models_to_the_export_drift_limits(repo_root):
    """deploy/arm64_smoke.sh cannot import siwnet.export (its interpreters have no torch): its copy
    of the limits must stay the export's."""
    script = (repo_root / "deploy" / "arm64_smoke.sh").read_text()
    limits = dict(re.findall(r"^(friction_limit|bound_limit)=([0-9.e-]+)$", script, re.MULTILINE))
    assert float(limits["friction_limit"]) == drift.FRICTION_P99_LIMIT
    assert float(limits["bound_limit"]) == drift.BOUND_P99_LIMIT
    assert "ARM64_SMOKE_INT8" in script and '"$friction_limit" "$bound_limit"' in script


def test_requantize_refuses_a_model_that_is_not_fp32(repo_root):
    int8 = onnx.load(str(repo_root / "models" / "siwnet-demo-int8.onnx"))
    with pytest.raises(ExportError, match=r"not an fp32 SIWNet model \(siwnet.quantization int8-qdq\)"):
        quantize.requantize_contract_model(int8, np.zeros((2, 324, 324, 3), np.uint8))
