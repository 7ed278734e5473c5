"""Is the grip label of a synthetic data set predictable from the BEV? (needs torch)

    siwnet synth --out work/learn --count 1200 --seed 11
    python benchmarks/synth_learnability.py work/learn

Trains a deliberately small CNN (four conv blocks, 108x108 BEVs) on three quarters of
the drives and reports its MAE on the other quarter against always predicting the
training mean, per road state and for frames with and without part of the ROI hidden.
A far smaller model than SIWNet, so its ratio is an upper bound of what SIWNet needs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import torch

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.labelled.labels import read_labels


def small_cnn() -> torch.nn.Module:
    def block(inputs: int, outputs: int) -> torch.nn.Module:
        return torch.nn.Sequential(
            torch.nn.Conv2d(inputs, outputs, 3, padding=1),
            torch.nn.BatchNorm2d(outputs),
            torch.nn.ReLU(),
            torch.nn.MaxPool2d(2),
        )

    return torch.nn.Sequential(
        block(3, 16),
        block(16, 32),
        block(32, 64),
        block(64, 96),
        torch.nn.AdaptiveAvgPool2d(1),
        torch.nn.Flatten(),
        torch.nn.Linear(96, 1),
        torch.nn.Sigmoid(),
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a folder written by `siwnet synth`")
    parser.add_argument("--epochs", type=int, default=25)
    parser.add_argument("--size", type=int, default=108, help="BEV side the CNN sees")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    labels = read_labels(args.folder / "labels.csv")
    records = [json.loads(line) for line in (args.folder / "metadata.jsonl").read_text().splitlines()]
    warp = BevWarp(load_calibration(args.folder / "camera.yaml"))
    bevs = np.stack(
        [
            cv2.resize(warp.warp(cv2.imread(str(frame.image))), (args.size, args.size), interpolation=cv2.INTER_AREA)
            for frame in labels.frames
        ]
    )
    target = np.array([frame.friction for frame in labels.frames], np.float32)
    groups = np.array([frame.group for frame in labels.frames])
    rng = np.random.default_rng(args.seed)
    unique = np.unique(groups)
    test_groups = set(rng.choice(unique, len(unique) // 4, replace=False))
    test = np.array([group in test_groups for group in groups])
    train = ~test

    torch.manual_seed(args.seed)
    torch.set_num_threads(2)
    images = torch.tensor(bevs).permute(0, 3, 1, 2).float() / 255.0
    mean = images[train].mean((0, 2, 3), keepdim=True)
    std = images[train].std((0, 2, 3), keepdim=True)
    images = (images - mean) / std
    targets = torch.tensor(target)
    model = small_cnn()
    optimizer = torch.optim.Adam(model.parameters(), 2e-3, weight_decay=1e-4)
    train_indices = np.where(train)[0]
    for _ in range(args.epochs):
        model.train()
        order = rng.permutation(train_indices)
        for start in range(0, len(order), 32):
            chosen = order[start : start + 32]
            batch = images[chosen]
            if rng.random() < 0.5:
                batch = batch.flip(3)
            loss = torch.mean((model(batch).squeeze(1) - targets[chosen]) ** 2)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    model.eval()
    with torch.no_grad():
        predicted = model(images[test]).squeeze(1).numpy()
    errors = np.abs(predicted - target[test])
    baseline = np.abs(target[train].mean() - target[test]).mean()
    print(
        f"{train.sum()} training frames, {test.sum()} test frames ({len(test_groups)} of {len(unique)} drives), "
        f"{args.epochs} epochs, {args.size}x{args.size} BEVs"
    )
    print(f"friction MAE {errors.mean():.4f}, always-the-mean MAE {baseline:.4f}, ratio {errors.mean() / baseline:.3f}")
    states = np.array([record["road_state"] for record in records])[test]
    print(
        "MAE by road state: "
        + ", ".join(
            f"{state} {errors[states == state].mean():.3f} ({(states == state).sum()})"
            for state in ("dry", "wet", "slush", "snow", "ice")
            if (states == state).any()
        )
    )
    hidden = np.array([record["occlusion"] for record in records])[test] > 0
    if hidden.any() and (~hidden).any():
        print(
            f"MAE with part of the ROI hidden {errors[hidden].mean():.3f} ({hidden.sum()}), "
            f"clear {errors[~hidden].mean():.3f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
