"""Camera augmentations before the warp: the ROI crop gives the runtime's BEV, the draws are seeded, the
paper's recipe is one switch away, and a fine-tune from the bundled model keeps its folded BatchNorm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

torch = pytest.importorskip("torch")

from siwnet.calibration.reading import load_calibration  # noqa: E402
from siwnet.calibration.warp import BevWarp  # noqa: E402
from siwnet.commands.train import main as train_main  # noqa: E402
from siwnet.export.from_onnx import load_weights  # noqa: E402
from siwnet.labelled.labels import read_labels  # noqa: E402
from siwnet.runtime import frames  # noqa: E402
from siwnet.training.camera_augment import CameraAugment, RoiCrop, augment_crop, camera_changes, degradation  # noqa: E402
from siwnet.training.checkpoint import load_checkpoint  # noqa: E402
from siwnet.training.data import BevDataset, augment_bev, bev_to_tensor  # noqa: E402
from siwnet.training.loader import _Frames  # noqa: E402
from siwnet.training.train import train  # noqa: E402
from siwnet.training.train_config import Augment, TrainConfig, TrainingError, load_config  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CAMERA = REPO / "examples/camera.yaml"
LABELS = REPO / "examples/labels.csv"


@pytest.fixture(scope="module")
def calibration():
    return load_calibration(CAMERA)


@pytest.fixture(scope="module")
def example_frame():
    return frames.decode_frame(frames.read_frame_bytes(read_labels(LABELS).frames[0].image))


def test_the_crop_warps_to_the_runtimes_bev_exactly(calibration, example_frame):
    roi = RoiCrop(calibration)
    crop = roi.cut(example_frame)
    assert roi.origin[0] % 16 == 0 and roi.origin[1] % 16 == 0
    assert crop.size < 0.4 * example_frame.size  # the point of the crop: a fraction of the frame
    assert np.array_equal(roi.warp(crop), BevWarp(calibration).warp(example_frame))


def test_draws_are_seeded_and_degradations_only_where_asked(calibration, example_frame):
    roi, settings = RoiCrop(calibration), CameraAugment(enabled=True, p=1.0, p_degrade=1.0)
    crop = roi.cut(example_frame)
    one = augment_crop(crop, roi, np.random.default_rng(4), settings)
    assert np.array_equal(one, augment_crop(crop, roi, np.random.default_rng(4), settings))
    assert not np.array_equal(one, augment_crop(crop, roi, np.random.default_rng(5), settings))
    kinds = [c.kind for c in camera_changes(np.random.default_rng(0), settings)]
    assert kinds[0] == "shake" and kinds[-1] == "jpeg" and "exposure" in kinds and "noise" in kinds
    assert {degradation(np.random.default_rng(s), settings).kind for s in range(40)} == {
        "fog",
        "low-light",
        "blur",
        "drops",
        "snow",
    }
    assert degradation(np.random.default_rng(0), CameraAugment(p_degrade=0.0)) is None


def test_the_papers_recipe_is_the_default_and_the_robust_one_a_switch(tmp_path):
    assert TrainConfig().augment.camera.enabled is False and TrainConfig().stage2.degrade is False
    assert load_config(REPO / "demo_model/train.yaml").augment.camera.enabled is False
    robust = load_config(REPO / "demo_model/finetune.yaml")
    assert robust.augment.camera.enabled and robust.stage2.degrade and robust.stage1.freeze_batch_norm
    assert robust.augment.camera.jpeg_quality == (25, 95)
    assert Path(robust.init) == REPO / "models/siwnet-demo.onnx"
    # the same recipe from scratch: the bundled model's, the switch on, nothing else changed
    scratch, paper = load_config(REPO / "demo_model/robust.yaml"), load_config(REPO / "demo_model/train.yaml")
    assert not scratch.init and scratch.augment.camera == robust.augment.camera and scratch.stage2.degrade
    assert (scratch.stage1, scratch.stage2.epochs, scratch.seed) == (paper.stage1, paper.stage2.epochs, paper.seed)


@pytest.mark.parametrize(
    "camera, message",
    [
        ({"jpeg_quality": [95]}, "expected 2 numbers"),
        ({"exposure": "bright"}, "expected 2 numbers"),
        ({"p": 1.5}, "probabilities in"),
        ({"exposure": [1.3, 0.7]}, "ranges"),
        ({"shakes": 2}, "unknown key"),
    ],
)
def test_bad_camera_settings_are_refused(tmp_path, camera, message):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"augment": {"camera": camera}}))
    with pytest.raises(TrainingError, match=message):
        load_config(path)


def test_without_the_camera_switch_the_batches_are_the_papers(calibration):
    labels = read_labels(LABELS).frames[:2]
    mean, std = (0.5, 0.5, 0.5), (0.2, 0.2, 0.2)
    plain = BevDataset(labels, calibration)
    cropped = BevDataset(labels, calibration, crops=True)
    paper = Augment()
    for index in range(2):
        expected = bev_to_tensor(augment_bev(plain.bev(index), np.random.default_rng((9, index)), paper), mean, std)
        x, _ = _Frames(cropped, mean, std, 9, paper)[index]
        assert torch.equal(x, expected)
    robust = Augment(camera=CameraAugment(enabled=True, p=1.0))
    x, _ = _Frames(cropped, mean, std, 9, robust)[0]
    again, _ = _Frames(cropped, mean, std, 9, robust)[0]
    assert torch.equal(x, again) and not torch.equal(x, _Frames(cropped, mean, std, 9, paper)[0][0])
    pair, _ = _Frames(cropped, mean, std, 9, robust, views=2)[0]
    assert pair.shape[0] == 2 and not torch.equal(pair[0], pair[1])


def test_a_fine_tune_from_the_onnx_model_keeps_its_folded_batch_norm(tmp_path):
    config = {
        "train": str(LABELS),
        "calib": str(CAMERA),
        "out": str(tmp_path / "run"),
        "batch_size": 4,
        "init": str(REPO / "models/siwnet-demo.onnx"),
        "cache": False,
        "stage1": {"epochs": 1, "lr": 0.001, "freeze_batch_norm": True, "consistency": 1.0},
        "stage2": {"epochs": 1, "lr": 0.001, "degrade": True},
        "augment": {"camera": {"enabled": True}},
    }
    path = tmp_path / "finetune.yaml"
    path.write_text(yaml.safe_dump(config))
    assert train_main(["--config", str(path)]) == 0  # `siwnet train` reads the ONNX model's weights back
    final = load_checkpoint(tmp_path / "run" / "siwnet.pt")
    with pytest.raises(TrainingError, match="is an ONNX model"):  # the library alone takes checkpoints
        train(load_config(path), log=lambda line: None)
    initial = load_weights(REPO / "models/siwnet-demo.onnx")
    assert final.mean == initial.mean and final.std == initial.std
    for name, value in initial.state_dict.items():
        if "running_" in name:
            assert torch.equal(final.state_dict[name], value), name  # batch statistics would have moved these
    assert not torch.equal(final.state_dict["conv1.weight"], initial.state_dict["conv1.weight"])
    assert "fine-tuned from siwnet-demo.onnx" in final.trained_on and "degraded frames" in final.trained_on
