"""Device choice, and data-parallel training under torchrun with 2 gloo processes on the CPU.

The DDP runs take a few seconds each (two processes importing torch, a tiny set of
96x96 BEVs); the step test proves the gradient averaging, the run tests the whole recipe.
"""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

torch = pytest.importorskip("torch")

from siwnet.training import distributed  # noqa: E402
from siwnet.training.checkpoint import load_checkpoint  # noqa: E402
from siwnet.training.distributed import per_process_batch, select_device  # noqa: E402
from siwnet.training.train_config import TrainingError  # noqa: E402


def test_device_selection():
    assert select_device("auto", cuda_available=False) == torch.device("cpu")
    assert select_device("auto", cuda_available=True, local_rank=1) == torch.device("cuda", 1)
    assert select_device("cuda", cuda_available=True) == torch.device("cuda", 0)
    assert select_device("cpu", cuda_available=True) == torch.device("cpu")
    with pytest.raises(TrainingError, match="no CUDA device"):
        select_device("cuda", cuda_available=False)
    assert distributed.backend_for(torch.device("cuda", 0)) == "nccl"
    assert distributed.backend_for(torch.device("cpu")) == "gloo"
    with pytest.raises(TrainingError, match=r"mixed precision \(amp\) is for CUDA"):
        distributed.setup("auto", amp=True, environ={}, cuda_available=False)
    assert distributed.placement().device == torch.device("cpu")


def test_the_global_batch_must_divide_over_the_processes():
    assert per_process_batch(32, 4) == 8
    with pytest.raises(TrainingError, match="multiple of 3"):
        per_process_batch(32, 3)


def test_no_cuda_calls_outside_the_device_choice(repo_root):
    """Tensors and modules move with .to(device); only training/distributed.py chooses the device."""
    files = [
        *sorted((repo_root / "training").glob("*.py")),
        *sorted((repo_root / "export").glob("*.py")),
        repo_root / "commands" / "train.py",
    ]
    files.remove(repo_root / "training" / "distributed.py")
    offenders = [
        f"{path.name}:{number}"
        for path in files
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if re.search(r"\.cuda\(", line)
    ]
    assert not offenders


def torchrun(*args, timeout=600):
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2", *args]
    result = subprocess.run(command, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


STEP_SCRIPT = textwrap.dedent("""
    import sys
    import torch
    from siwnet.training import distributed
    from siwnet.training.model import SIWNet
    from siwnet.training.train import make_optimizers
    from siwnet.training.train_config import TrainConfig

    where = distributed.setup("cpu")
    torch.manual_seed(0)
    model = SIWNet().eval()  # BatchNorm on its running statistics: the step depends on the gradients only
    optimizer = make_optimizers(model, TrainConfig())[0]
    x, y = torch.load(sys.argv[1])
    half = len(y) // where.world_size
    mine = slice(where.rank * half, (where.rank + 1) * half)
    net = distributed.for_stage(model, 1)
    friction, _, _ = net(x[mine])
    distributed.backward_and_step(optimizer, torch.mean((friction - y[mine]) ** 2))
    if where.is_main:
        torch.save(model.state_dict(), sys.argv[2])
    distributed.teardown()
""")


@pytest.mark.slow  # two processes importing torch
def test_one_ddp_step_on_two_halves_is_one_step_on_the_whole_batch(tmp_path):
    from siwnet.training.model import SIWNet
    from siwnet.training.train import make_optimizers
    from siwnet.training.train_config import TrainConfig

    generator = torch.Generator().manual_seed(1)
    x, y = torch.randn(8, 3, 64, 64, generator=generator), torch.rand(8, generator=generator)
    torch.save((x, y), tmp_path / "batch.pt")
    (tmp_path / "step.py").write_text(STEP_SCRIPT)
    torchrun(str(tmp_path / "step.py"), str(tmp_path / "batch.pt"), str(tmp_path / "ddp.pt"))

    torch.manual_seed(0)
    model = SIWNet().eval()
    before = {name: value.clone() for name, value in model.state_dict().items()}
    optimizer = make_optimizers(model, TrainConfig())[0]
    friction, _, _ = model(x)
    optimizer.zero_grad()
    torch.mean((friction - y) ** 2).backward()
    optimizer.step()
    ddp = torch.load(tmp_path / "ddp.pt", weights_only=True)
    moved = 0
    for name, value in model.state_dict().items():
        torch.testing.assert_close(ddp[name], value, rtol=1e-5, atol=1e-6, msg=name)
        moved += not torch.equal(value, before[name])
    assert moved > 20  # the step changed the weights, and both runs changed them alike


def write_bevs(folder: Path, count: int, seed: int) -> Path:
    """Already-cropped BEVs whose brightness follows the grip, in the reference CSV format."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(count):
        grip = rng.uniform(0.09, 0.82)
        image = np.clip(rng.normal(40 + 180 * (grip - 0.09) / 0.73, 20, (96, 96, 3)), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"bev_{i:03d}.png"), image)
        rows.append(f"bev_{i:03d}.png,{grip:.4f}")
    (folder / "labels.csv").write_text("\n".join(rows) + "\n")
    return folder / "labels.csv"


STOP_SCRIPT = textwrap.dedent("""
    import sys
    from siwnet.training import distributed, train as train_module
    from siwnet.training.train_config import load_config

    class Interrupted(Exception):
        pass

    calls = []
    average = distributed.average

    def stop_on_second_epoch(value):
        calls.append(value)
        if len(calls) == 2:  # every process, after the first epoch's checkpoint
            raise Interrupted
        return average(value)

    distributed.setup("cpu")
    train_module.distributed.average = stop_on_second_epoch
    try:
        train_module.train(load_config(sys.argv[1]))
    except Interrupted:
        pass
    distributed.teardown()
""")


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory):
    root = tmp_path_factory.mktemp("ddp")
    config = {
        "train": str(write_bevs(root / "train", 12, 1)),
        "val": str(write_bevs(root / "val", 6, 2)),
        "seed": 3,
        "batch_size": 8,
        "stage1": {"epochs": 2, "lr": 0.01, "step_epochs": 1},
        "stage2": {"epochs": 1, "lr": 0.003},
    }

    def write(out: Path) -> Path:
        path = out.parent / f"{out.name}.yaml"
        path.write_text(yaml.safe_dump({**config, "out": str(out)}))
        return path

    return write


@pytest.fixture(scope="module")
def ddp_run(tiny_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("uninterrupted") / "run"
    result = torchrun("-m", "siwnet", "train", "--config", str(tiny_config(out)), "--device", "cpu")
    return out, result


@pytest.mark.slow  # two processes importing torch
def test_ddp_run_finishes_logs_once_and_exports(ddp_run, tmp_path):
    out, result = ddp_run
    lines = result.stdout.splitlines()
    # Rank 0 alone logs: each epoch once, with the validation of the whole set.
    assert sum("stage 1 epoch 1/2" in line for line in lines) == 1, result.stdout
    assert any("stage 2 epoch 1/1" in line and "coverage" in line for line in lines)
    assert sorted(p.name for p in out.iterdir()) == ["last.pt", "siwnet.pt"]
    assert load_checkpoint(out / "last.pt").extra["processes"] == 2
    model = tmp_path / "ddp.onnx"
    export = subprocess.run(
        [sys.executable, "-m", "siwnet", "export", str(out / "siwnet.pt"), "-o", str(model)],
        capture_output=True,
        text=True,
    )
    assert export.returncode == 0, export.stderr
    from siwnet.runtime.estimator import FrictionEstimator

    estimate = FrictionEstimator(model, None, threads=1).estimate_bevs(np.full((1, 324, 324, 3), 128, np.uint8))[0]
    assert estimate.valid and 0 <= estimate.friction <= 1


@pytest.mark.slow  # two processes importing torch
def test_resume_under_torchrun_reaches_the_uninterrupted_weights(ddp_run, tiny_config, tmp_path):
    reference, _ = ddp_run
    out = tmp_path / "run"
    config = tiny_config(out)
    (tmp_path / "stop.py").write_text(STOP_SCRIPT)
    torchrun(str(tmp_path / "stop.py"), str(config))
    assert (out / "last.pt").exists() and not (out / "siwnet.pt").exists()
    assert load_checkpoint(out / "last.pt").extra["epoch"] == 1
    resumed = torchrun("-m", "siwnet", "train", "--config", str(config), "--resume", "--device", "cpu")
    assert "resuming from" in resumed.stdout
    expected = load_checkpoint(reference / "siwnet.pt").state_dict
    got = load_checkpoint(out / "siwnet.pt").state_dict
    for name in expected:
        torch.testing.assert_close(got[name], expected[name], rtol=0, atol=1e-6, msg=name)


@pytest.mark.slow  # two processes importing torch
def test_a_batch_that_does_not_divide_is_refused_on_every_rank(tiny_config, tmp_path):
    config = tiny_config(tmp_path / "run")
    data = yaml.safe_load(config.read_text())
    config.write_text(yaml.safe_dump({**data, "batch_size": 7}))
    command = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc-per-node",
        "2",
        "-m",
        "siwnet",
        "train",
        "--config",
        str(config),
        "--device",
        "cpu",
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode != 0
    assert "batch_size 7 does not divide over 2 processes" in result.stderr
    assert not (tmp_path / "run").exists()


def test_loader_workers_change_the_speed_never_the_batches(tmp_path):
    from siwnet.labelled.labels import read_labels
    from siwnet.training.data import BevDataset
    from siwnet.training.loader import frame_batches
    from siwnet.training.train_config import Augment

    frames = list(read_labels(write_bevs(tmp_path / "bevs", 5, 4)).frames)
    mean, std = (0.4, 0.4, 0.4), (0.2, 0.2, 0.2)
    order = [3, 0, 4, 1, 2]
    inline = list(frame_batches(BevDataset(frames, cache=True), order, 2, mean, std, 11, Augment(), workers=0))
    forked = list(frame_batches(BevDataset(frames, cache=True), order, 2, mean, std, 11, Augment(), workers=2))
    assert [len(y) for _, y in inline] == [2, 2, 1]
    for (x0, y0), (x1, y1) in zip(inline, forked, strict=True):
        assert torch.equal(x0, x1) and torch.equal(y0, y1)
    plain = next(iter(frame_batches(BevDataset(frames), order, 5, mean, std)))[0]
    assert not torch.equal(plain, torch.cat([x for x, _ in inline]))  # the augmentation did act
