"""Shared fixtures. Training-side fixtures skip where the [train] extra is not installed."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def checkpoint_path(tmp_path_factory):
    """A randomly initialised SIWNet (fixed seed) saved as a siwnet checkpoint."""
    torch = pytest.importorskip("torch")
    from siwnet.training.checkpoint import Checkpoint, save_checkpoint
    from siwnet.training.model import SIWNet

    torch.manual_seed(0)
    model = SIWNet()
    # Non-trivial BN statistics, so that the export exercises them.
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.1, 0.1)
            module.running_var.uniform_(0.5, 1.5)
    path = tmp_path_factory.mktemp("checkpoint") / "random.pt"
    save_checkpoint(Checkpoint(model.state_dict(), trained_on="random weights (test fixture)"), path)
    return path


@pytest.fixture(scope="session")
def onnx_model_path(checkpoint_path, tmp_path_factory):
    """The random checkpoint exported to the ONNX model contract (fp32, 90% interval)."""
    from siwnet.export.onnx_export import export_onnx
    from siwnet.training.checkpoint import load_checkpoint

    path = tmp_path_factory.mktemp("onnx") / "random.onnx"
    export_onnx(load_checkpoint(checkpoint_path), path)
    return path


@pytest.fixture(scope="session")
def small_camera_path(tmp_path_factory):
    """A 480x288 camera whose road ROI covers most of the frame, for fast runtime tests
    (frames of this size decode in about a millisecond; the BEV is the model's 324x324)."""
    from siwnet.calibration.create import calibration_from_points
    from siwnet.calibration.writing import save_calibration

    calibration = calibration_from_points((480, 288), [[150, 60], [330, 60], [470, 280], [10, 280]], camera_name="small")
    path = tmp_path_factory.mktemp("camera") / "small.yaml"
    save_calibration(calibration, path)
    return path
