"""ONNX export: parity with PyTorch, the model contract, batching, repeatability, refusal."""

import os
import stat

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from siwnet.commands.export import main as export_main  # noqa: E402
from siwnet.export import onnx_export  # noqa: E402
from siwnet.regular_files import NotARegularFileError  # noqa: E402
from siwnet.training.checkpoint import load_checkpoint  # noqa: E402

METADATA_KEYS = {
    "siwnet.format",
    "siwnet.input_size",
    "siwnet.channel_order",
    "siwnet.mean",
    "siwnet.std",
    "siwnet.interval_level",
    "siwnet.sigma_scale",
    "siwnet.grip_range",
    "siwnet.quantization",
    "siwnet.weights_sha256",
    "siwnet.trained_on",
    "siwnet.min_onnxruntime",
    "siwnet.known_answers",
    "siwnet.graph_sha256",
}


def deployed(checkpoint_path, level=0.9, scale=1.0):
    checkpoint = load_checkpoint(checkpoint_path)
    return onnx_export.DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std, level, scale).eval()


@pytest.mark.slow
def test_parity_on_random_and_constant_colour_images(checkpoint_path, onnx_model_path):
    rng = np.random.default_rng(7)
    random = rng.integers(0, 256, (4, 324, 324, 3), dtype=np.uint8)
    constant = np.stack([np.full((324, 324, 3), c, np.uint8) for c in (0, 37, 128, 255)])
    constant[1, ..., 2] = 200  # one non-grey constant, so the channel order matters
    module = deployed(checkpoint_path)
    for bevs in (random, constant):
        ours = onnx_export.run_onnx(onnx_model_path, bevs)
        reference = onnx_export.run_torch(module, bevs)
        for name in ("friction", "sigma"):
            assert np.max(np.abs(ours[name] - reference[name])) <= 1e-5
        for name in ("lower", "upper"):
            assert np.max(np.abs(ours[name] - reference[name])) <= 2e-5


@pytest.mark.slow
def test_preprocessing_in_the_graph_is_bgr_to_normalised_rgb(checkpoint_path, onnx_model_path):
    """The graph must equal the network fed with RGB, /255, (x - mean) / std, NCHW."""
    checkpoint = load_checkpoint(checkpoint_path)
    model = checkpoint.model()
    bevs = np.random.default_rng(3).integers(0, 256, (2, 324, 324, 3), dtype=np.uint8)
    rgb = torch.from_numpy(bevs[..., ::-1].copy()).permute(0, 3, 1, 2).float() / 255
    mean = torch.tensor(checkpoint.mean).view(1, 3, 1, 1)
    std = torch.tensor(checkpoint.std).view(1, 3, 1, 1)
    with torch.no_grad():
        friction, sigma, _ = model((rgb - mean) / std)
    ours = onnx_export.run_onnx(onnx_model_path, bevs)
    np.testing.assert_allclose(ours["friction"], friction.numpy(), atol=1e-5)
    np.testing.assert_allclose(ours["sigma"], sigma.numpy(), atol=1e-5)
    swapped = onnx_export.run_onnx(onnx_model_path, bevs[..., ::-1].copy())
    assert np.max(np.abs(swapped["friction"] - ours["friction"])) > 1e-4


def test_model_contract(onnx_model_path, checkpoint_path):
    model = onnx.load(str(onnx_model_path))
    onnx.checker.check_model(model, full_check=True)
    assert max(op.version for op in model.opset_import if op.domain in ("", "ai.onnx")) >= 17
    (bev,) = model.graph.input
    assert bev.name == "bev"
    assert bev.type.tensor_type.elem_type == onnx.TensorProto.UINT8
    dims = bev.type.tensor_type.shape.dim
    assert dims[0].dim_param and not dims[0].HasField("dim_value")
    assert [d.dim_value for d in dims[1:]] == [324, 324, 3]
    assert [o.name for o in model.graph.output] == ["friction", "sigma", "lower", "upper"]
    for output in model.graph.output:
        assert output.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
        assert len(output.type.tensor_type.shape.dim) == 1
    meta = {p.key: p.value for p in model.metadata_props}
    assert set(meta) == METADATA_KEYS
    checkpoint = load_checkpoint(checkpoint_path)
    assert meta["siwnet.format"] == "1" and meta["siwnet.input_size"] == "324"
    assert meta["siwnet.channel_order"] == "BGR" and meta["siwnet.interval_level"] == "0.9"
    assert meta["siwnet.grip_range"] == "0.09,0.82" and meta["siwnet.quantization"] == "none"
    assert float(meta["siwnet.sigma_scale"]) == 1.0
    np.testing.assert_allclose([float(v) for v in meta["siwnet.mean"].split(",")], checkpoint.mean, rtol=1e-7)
    np.testing.assert_allclose([float(v) for v in meta["siwnet.std"].split(",")], checkpoint.std, rtol=1e-7)
    assert meta["siwnet.weights_sha256"] == checkpoint.weights_sha256()
    assert meta["siwnet.trained_on"] == "random weights (test fixture)"
    # The lowest IR version of opset 18, which onnxruntime opens from 1.15 on (not the onnx package's own).
    assert model.ir_version == 8 and meta["siwnet.min_onnxruntime"] == "1.15"


def test_batch_of_one_equals_batch_of_eight(onnx_model_path):
    bevs = np.random.default_rng(11).integers(0, 256, (8, 324, 324, 3), dtype=np.uint8)
    batch = onnx_export.run_onnx(onnx_model_path, bevs)
    for i in (0, 5):
        single = onnx_export.run_onnx(onnx_model_path, bevs[i : i + 1])
        for name in onnx_export.OUTPUT_NAMES:
            assert single[name].shape == (1,)
            assert abs(single[name][0] - batch[name][i]) <= 1e-6


def test_outputs_are_a_valid_interval(onnx_model_path):
    out = onnx_export.run_onnx(onnx_model_path, onnx_export.parity_images())
    assert np.all(out["lower"] <= out["friction"]) and np.all(out["friction"] <= out["upper"])
    assert np.all(out["lower"] >= 0) and np.all(out["upper"] <= 1)


@pytest.mark.slow
def test_export_is_repeatable_and_sigma_scale_is_baked_in(checkpoint_path, onnx_model_path, tmp_path):
    again = tmp_path / "again.onnx"
    scaled = tmp_path / "scaled.onnx"
    assert export_main([str(checkpoint_path), "-o", str(again)]) == 0
    assert export_main([str(checkpoint_path), "-o", str(scaled), "--sigma-scale", "2", "--interval-level", "0.8"]) == 0
    bevs = onnx_export.parity_images()
    first, second = onnx_export.run_onnx(onnx_model_path, bevs), onnx_export.run_onnx(again, bevs)
    for name in onnx_export.OUTPUT_NAMES:
        assert np.array_equal(first[name], second[name])
    wide = onnx_export.run_onnx(scaled, bevs)
    np.testing.assert_allclose(wide["sigma"], 2 * first["sigma"], rtol=1e-6)
    np.testing.assert_allclose(wide["friction"], first["friction"], atol=1e-7)
    meta = {p.key: p.value for p in onnx.load(str(scaled)).metadata_props}
    assert meta["siwnet.sigma_scale"] == "2" and meta["siwnet.interval_level"] == "0.8"


@pytest.mark.slow
def test_export_refuses_to_write_when_onnxruntime_disagrees(checkpoint_path, tmp_path, monkeypatch, capsys):
    real_run_torch = onnx_export.run_torch

    def drifting_torch(module, bevs):
        outputs = real_run_torch(module, bevs)
        outputs["upper"] = outputs["upper"] - 3e-5
        return outputs

    monkeypatch.setattr(onnx_export, "run_torch", drifting_torch)
    target = tmp_path / "refused.onnx"
    assert export_main([str(checkpoint_path), "-o", str(target)]) == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and "upper 3.0" in message and "not written" in message
    assert not target.exists() and list(tmp_path.iterdir()) == []


def test_export_of_a_bad_checkpoint_is_one_line_and_exit_2(tmp_path, capsys):
    bogus = tmp_path / "bogus.pt"
    bogus.write_bytes(b"not a checkpoint at all")
    assert export_main([str(bogus), "-o", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bogus.pt" in err


def test_export_never_replaces_a_fifo_or_device(checkpoint_path, tmp_path, capsys):
    fifo = tmp_path / "model.onnx"
    os.mkfifo(fifo)
    assert export_main([str(checkpoint_path), "-o", str(fifo)]) == 2  # refused before the export's work
    err = capsys.readouterr().err
    assert "FIFO" in err and "not a regular file" in err and err.count("\n") == 1
    with pytest.raises(NotARegularFileError):
        onnx_export.save_model(onnx.ModelProto(), fifo)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and os.listdir(tmp_path) == ["model.onnx"]
