"""Stage 2 on cached head inputs and `siwnet train-sigma`: the backbone stays, the head learns sigma."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from siwnet.commands.train_sigma import main as train_sigma_main  # noqa: E402
from siwnet.training.checkpoint import load_checkpoint  # noqa: E402
from siwnet.training.model import FEATURES  # noqa: E402
from siwnet.training.sigma_head import head_sigma, train_head  # noqa: E402
from siwnet.training.train_config import Stage2  # noqa: E402


def noisy_frames(count, seed):
    """Features whose first component says how large the error is."""
    rng = np.random.default_rng(seed)
    features = rng.normal(0, 0.1, (count, FEATURES)).astype(np.float32)
    hard = rng.random(count) < 0.5
    features[:, 0] = np.where(hard, 3.0, -3.0)
    friction = rng.uniform(0.3, 0.7, count)
    target = np.clip(friction + rng.normal(0, np.where(hard, 0.15, 0.03)), 0, 1)
    return features, friction, target, hard


@pytest.mark.slow
def test_a_head_trained_on_cached_inputs_gives_hard_frames_a_larger_sigma():
    features, friction, target, _ = noisy_frames(400, 0)
    head = train_head(features, friction, target, Stage2(epochs=40, lr=0.002, dropout=0.0))
    test_features, test_friction, _, hard = noisy_frames(200, 1)
    sigma = head_sigma(head, test_features, test_friction)
    assert sigma[hard].mean() > 2 * sigma[~hard].mean()


@pytest.mark.slow
def test_without_friction_input_the_head_ignores_f_hat():
    features, friction, target, _ = noisy_frames(100, 2)
    head = train_head(features, friction, target, Stage2(epochs=2, friction_input=False))
    assert torch.all(head.net[0].weight[:, FEATURES] == 0)
    assert np.allclose(head_sigma(head, features[:5], np.zeros(5)), head_sigma(head, features[:5], np.ones(5)))


@pytest.mark.slow
def test_train_sigma_replaces_only_the_head(checkpoint_path, tmp_path, capsys):
    import cv2

    rows = []
    for i in range(12):
        cv2.imwrite(str(tmp_path / f"bev_{i}.png"), np.full((64, 64, 3), 20 * i, np.uint8))
        rows.append(f"bev_{i}.png,{0.1 + 0.05 * i:.2f}")
    (tmp_path / "labels.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "sigma.yaml").write_text("stage2:\n  epochs: 2\n  lr: 0.01\n  data: labels.csv\n")
    out = tmp_path / "sigma.pt"
    assert train_sigma_main([str(checkpoint_path), "--config", str(tmp_path / "sigma.yaml"), "-o", str(out)]) == 0
    before, after = load_checkpoint(checkpoint_path).state_dict, load_checkpoint(out)
    for name, tensor in before.items():
        assert torch.equal(tensor, after.state_dict[name]) != name.startswith("pi_head."), name
    assert "sigma head 2 epochs" in after.trained_on and "labels.csv (12 frames" in after.trained_on
    assert train_sigma_main([str(checkpoint_path), "--data", str(tmp_path / "nope.csv"), "-o", str(out)]) == 2
    assert "Traceback" not in capsys.readouterr().err
