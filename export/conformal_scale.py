"""The split-conformal sigma scale, fitted on a labelled conformal set.

Each frame's smallest covering scale (the smallest s for which the HDI of
TN(f_hat, s * sigma_hat) holds its label) is a conformity score; the scale is their
ceil((n + 1) * level)-th smallest, so that on frames exchangeable with the set the
interval covers its level at least (siwnet.labelled.metrics.conformal_sigma_scale).
"""

from __future__ import annotations

import numpy as np

from siwnet.export.onnx_export import DeployedSIWNet, run_torch
from siwnet.labelled import metrics
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.distinct_frames import check_distinct
from siwnet.labelled.labels import read_labels
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.training.checkpoint import Checkpoint


def fit_sigma_scale(
    checkpoint: Checkpoint, val_csv, calibration=None, level: float = DEFAULT_INTERVAL_LEVEL, batch_size: int = 16
):
    """(ConformalScale, coverage before, coverage after) on the conformal set.

    ValueError (one line) when the set is too small for the level or holds copies of one frame.
    """
    labels = read_labels(val_csv)
    check_distinct((f.image for f in labels.frames), f"conformal set {val_csv}")
    needed = metrics.conformal_set_size(level)
    if len(labels.frames) < needed:  # say so before any frame is read
        raise ValueError(
            f"{val_csv}: {len(labels.frames)} frames are too few for a split-conformal sigma scale at "
            f"level {level:g}, which needs at least {needed}"
        )
    source = BevSource(calibration)
    module = DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std, level, 1.0).eval()
    friction, sigma = [], []
    for start in range(0, len(labels.frames), batch_size):
        bevs = np.stack([source.load(f.image) for f in labels.frames[start : start + batch_size]])
        out = run_torch(module, bevs)
        friction.append(out["friction"])
        sigma.append(out["sigma"])
    friction, sigma = np.concatenate(friction).astype(np.float64), np.concatenate(sigma).astype(np.float64)
    target = np.array([f.friction for f in labels.frames])
    fitted = metrics.conformal_sigma_scale(target, friction, sigma, level)
    before = metrics.coverage_with_scale(target, friction, sigma, 1.0, level)
    after = metrics.coverage_with_scale(target, friction, sigma, fitted.scale, level)
    return fitted, before, after
