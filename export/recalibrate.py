"""Interval recalibration: the sigma scale that makes the interval cover its level on validation data."""

from __future__ import annotations

import numpy as np

from siwnet.export.onnx_export import DeployedSIWNet, run_torch
from siwnet.labelled import metrics
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.labels import read_labels
from siwnet.training.checkpoint import Checkpoint


def sigma_scale_for(checkpoint: Checkpoint, val_csv, calibration=None, level: float = 0.9, batch_size: int = 16):
    """(scale, coverage before, coverage after) on the validation set."""
    labels = read_labels(val_csv)
    source = BevSource(calibration)
    module = DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std, level, 1.0).eval()
    friction, sigma = [], []
    for start in range(0, len(labels.frames), batch_size):
        bevs = np.stack([source.load(f.image) for f in labels.frames[start:start + batch_size]])
        out = run_torch(module, bevs)
        friction.append(out["friction"])
        sigma.append(out["sigma"])
    friction, sigma = np.concatenate(friction).astype(np.float64), np.concatenate(sigma).astype(np.float64)
    target = np.array([f.friction for f in labels.frames])
    scale = metrics.fit_sigma_scale(target, friction, sigma, level)
    before = metrics.coverage_with_scale(target, friction, sigma, 1.0, level)
    after = metrics.coverage_with_scale(target, friction, sigma, scale, level)
    return scale, before, after
