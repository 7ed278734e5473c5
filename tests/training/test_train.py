"""`siwnet train` end to end on a tiny set of BEV images, then export and `siwnet eval`."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import yaml

torch = pytest.importorskip("torch")

from siwnet.commands.train import main as train_main  # noqa: E402
from siwnet.training.checkpoint import load_checkpoint  # noqa: E402
from siwnet.training.train import train  # noqa: E402
from siwnet.training.train_config import load_config  # noqa: E402


def write_bevs(folder, count, seed):
    """Already-cropped BEV images whose brightness follows the grip, in the reference CSV format."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(count):
        grip = rng.uniform(0.09, 0.82)
        level = 40 + 180 * (grip - 0.09) / 0.73
        image = np.clip(rng.normal(level, 20, (96, 96, 3)), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"bev_{i:03d}.png"), image)
        rows.append(f"bev_{i:03d}.png,{grip:.4f}")
    (folder / "labels.csv").write_text("\n".join(rows) + "\n")
    return folder / "labels.csv"


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("bevs")
    return write_bevs(root / "train", 12, 1), write_bevs(root / "val", 8, 2)


def write_config(path, train_csv, val_csv, out, epochs1=2, epochs2=2, seed=3):
    config = {
        "train": str(train_csv),
        "val": str(val_csv),
        "out": str(out),
        "seed": seed,
        "batch_size": 8,
        "stage1": {"epochs": epochs1, "lr": 0.01, "step_epochs": 1},
        "stage2": {"epochs": epochs2, "lr": 0.003},
    }
    path.write_text(yaml.safe_dump(config))
    return path


@pytest.fixture(scope="module")
def reference_run(data, tmp_path_factory):
    """An uninterrupted run (2 + 2 epochs): its final checkpoint and its log lines."""
    train_csv, val_csv = data
    folder = tmp_path_factory.mktemp("reference")
    lines = []
    final = train(load_config(write_config(folder / "tiny.yaml", train_csv, val_csv, folder / "run")), log=lines.append)
    return final, lines


@pytest.mark.slow
def test_two_stages_train_export_and_evaluate(data, reference_run, tmp_path):
    train_csv, val_csv = data
    final, lines = reference_run
    stage1_only = load_config(write_config(tmp_path / "s1.yaml", train_csv, val_csv, tmp_path / "run1", epochs2=0))
    after_stage1 = load_checkpoint(train(stage1_only, log=lambda _: None)).state_dict
    trained = load_checkpoint(final)

    # Stage 2 does not touch the backbone or the point head (BatchNorm statistics included).
    for name, tensor in after_stage1.items():
        if name.startswith("pi_head."):
            assert not torch.equal(tensor, trained.state_dict[name]), name
        else:
            assert torch.equal(tensor, trained.state_dict[name]), name
    stage2 = [h["loss"] for h in load_checkpoint(final.parent / "last.pt").extra["history"] if h["stage"] == 2]
    assert len(stage2) == 2 and stage2[-1] < stage2[0]
    assert any("stage 2 epoch 2/2" in line and "coverage" in line for line in lines)
    # The training set's own normalisation is recorded.
    assert trained.mean != (0.39497562, 0.37916522, 0.35401782) and all(0 < s < 1 for s in trained.std)

    model = tmp_path / "tiny.onnx"
    # 8 frames are too few for a split-conformal 0.9 interval (9 needed), enough for 0.8.
    assert (
        subprocess.run(
            [
                sys.executable,
                "-m",
                "siwnet",
                "export",
                str(final),
                "-o",
                str(model),
                "--conformal-set",
                str(val_csv),
                "--interval-level",
                "0.8",
            ],
            capture_output=True,
        ).returncode
        == 0
    )
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "siwnet",
            "eval",
            "--model",
            str(model),
            "--data",
            str(val_csv),
            "--val",
            str(val_csv),
            "--json",
        ],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    scores = json.loads(result.stdout)
    assert scores["frames"] == 8 and 0 <= scores["siwnet"]["mae"] < 1 and scores["siwnet"]["crps"] > 0
    # The 8th smallest of 8 covering scales: all 8 inside in PyTorch, the widest on its interval's
    # edge, where onnxruntime's float32 may put it just outside.
    assert scores["siwnet"]["coverage"] >= 0.875
    table = subprocess.run(
        [sys.executable, "-m", "siwnet", "eval", "--model", str(model), "--data", str(val_csv)],
        capture_output=True,
        text=True,
    ).stdout
    assert "SIWNet" in table and "e80 baseline" in table and "CRPS" in table  # the 0.8 interval


class Interrupted(Exception):
    pass


@pytest.mark.parametrize("stop_after", ["stage 1 epoch 1/2", "stage 2 epoch 1/2"])
@pytest.mark.slow
def test_resume_reaches_the_same_weights(data, reference_run, tmp_path, stop_after):
    train_csv, val_csv = data
    reference, _ = reference_run
    config = load_config(write_config(tmp_path / "b.yaml", train_csv, val_csv, tmp_path / "b"))

    def stop(line):
        if stop_after in line:
            raise Interrupted

    with pytest.raises(Interrupted):
        train(config, log=stop)
    assert not (tmp_path / "b" / "siwnet.pt").exists()
    resumed = train(config, resume=True, log=lambda _: None)
    expected, got = load_checkpoint(reference).state_dict, load_checkpoint(resumed).state_dict
    for name in expected:
        assert torch.equal(expected[name], got[name]), name


def test_bad_rows_are_reported_together_and_nothing_trains(tmp_path, capsys):
    folder = tmp_path / "data"
    write_bevs(folder, 3, 0)
    (folder / "labels.csv").write_text("bev_000.png,0.5\nmissing.png,0.4\nbev_001.png,0.95\nbev_002.png,0.3\n")
    assert train_main(["--train", str(folder / "labels.csv"), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "line 2" in err and "line 3" in err
    assert not (tmp_path / "run").exists()


def test_unknown_config_key_is_one_line(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("train: x.csv\nstage1: {epochs: 3, learning_rate: 0.1}\n")
    assert train_main(["--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "learning_rate" in err
