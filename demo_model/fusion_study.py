"""Fusion along synthetic drives (siwnet.runtime.fusion): per frame against fused, and the
process noise chosen on validation drives.

Per-frame estimates come from cached head inputs (demo_model/head_inputs.py): f_hat, and
sigma from a checkpoint's sigma head (default: the bundled model's own) times its
split-conformal scale on the conformal set. The process noise is the grid value whose
fused interval score on the validation drives is lowest among those covering 0.88-0.92
(the closest to 0.90 if none does); the test drives then score it once.

    python demo_model/fusion_study.py --cache work/u/cache [--head CHECKPOINT] [--window 10]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from siwnet.labelled import metrics
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.runtime import truncnorm
from siwnet.runtime.fusion import fuse_sequence

LEVEL = DEFAULT_INTERVAL_LEVEL
BUNDLED_SCALE = 0.90292338
GRID = (1e-4, 1e-3, 5e-3, 1e-2, 2e-2, 5e-2, 0.1, 0.2, 0.5)


def load(cache: Path, name: str) -> dict:
    with np.load(cache / f"{name}.npz") as data:
        return {k: data[k] for k in data.files}


def raw_sigma(s: dict, head_path: str | None) -> np.ndarray:
    if head_path is None:
        return s["sigma"] / BUNDLED_SCALE
    from siwnet.training.checkpoint import load_checkpoint
    from siwnet.training.sigma_head import head_sigma

    return head_sigma(load_checkpoint(head_path).model().pi_head, s["features"], s["friction"])


def fused(s: dict, sigma: np.ndarray, window: float, q: float):
    """Fused arrays in time order (each drive its own run: drives are hours apart)."""
    order = np.argsort(s["timestamp"], kind="stable")
    out = fuse_sequence(s["friction"][order], sigma[order], s["timestamp"][order], window, q, LEVEL)
    back = np.empty_like(order)
    back[order] = np.arange(len(order))
    return tuple(column[back] for column in out)


def score(s: dict, friction, sigma, lower, upper) -> dict:
    return metrics.score(s["target"], friction, lower, upper, LEVEL, sigma=sigma).as_dict()


def run(cache: Path, head: str | None, window: float) -> dict:
    calib, val, test = (load(cache, n) for n in ("calib", "drives-val", "drives-test"))
    scale = metrics.conformal_sigma_scale(calib["target"], calib["friction"], raw_sigma(calib, head), LEVEL).scale
    result = {
        "sigma_scale": scale,
        "window_s": window,
        "frames": {"val": len(val["target"]), "test": len(test["target"])},
        "drives": {"val": len(set(val["group"])), "test": len(set(test["group"]))},
        "grid": {},
    }
    val_sigma = raw_sigma(val, head) * scale
    for q in GRID:
        result["grid"][q] = score(val, *fused(val, val_sigma, window, q))
    inside = [q for q in GRID if 0.88 <= result["grid"][q]["coverage"] <= 0.92]
    chosen = (
        min(inside, key=lambda q: result["grid"][q]["interval_score"])
        if inside
        else min(GRID, key=lambda q: abs(result["grid"][q]["coverage"] - LEVEL))
    )
    result["process_noise"] = chosen
    sigma = raw_sigma(test, head) * scale
    lower, upper = truncnorm.hdi(test["friction"], sigma, LEVEL)
    result["test_per_frame"] = score(test, test["friction"], sigma, lower, upper)
    result["test_fused"] = score(test, *fused(test, sigma, window, chosen))
    val_lower, val_upper = truncnorm.hdi(val["friction"], val_sigma, LEVEL)
    result["val_per_frame"] = score(val, val["friction"], val_sigma, val_lower, val_upper)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, required=True)
    parser.add_argument("--head", help="checkpoint whose sigma head gives sigma (default: the bundled model's)")
    parser.add_argument("--window", type=float, default=10.0, help="--smooth SECONDS (default 10)")
    args = parser.parse_args()
    print(json.dumps(run(args.cache, args.head, args.window), indent=1))


if __name__ == "__main__":
    main()
