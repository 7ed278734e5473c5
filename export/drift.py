"""Drift of a quantised model from its fp32 model on held-out frames, and the limits it must keep.

Limits (both models run by onnxruntime on the same BEVs): the 99th percentile of
|friction difference| at most 0.01, of |bound difference| (each of lower and upper) at
most 0.02, and, where the frames have labels, a mean absolute error that changes by at
most 0.005.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from siwnet.export.onnx_export import run_onnx
from siwnet.runtime.known_answers import QUANTISED_LIMITS

# The same limits hold each of the model's known answers on every CPU it runs on.
FRICTION_P99_LIMIT = QUANTISED_LIMITS["friction"]
BOUND_P99_LIMIT = QUANTISED_LIMITS["bounds"]
MAE_CHANGE_LIMIT = 0.005
BATCH = 8


@dataclass(frozen=True)
class DriftReport:
    frames: int
    friction_p99: float  # 99th percentile of |int8 - fp32| friction
    sigma_p99: float  # informative: sigma has no limit of its own, the bounds carry it
    lower_p99: float
    upper_p99: float
    mae_fp32: float | None  # None without labels
    mae_int8: float | None

    @property
    def bound_p99(self) -> float:
        return max(self.lower_p99, self.upper_p99)

    @property
    def mae_change(self) -> float | None:
        return None if self.mae_fp32 is None else self.mae_int8 - self.mae_fp32

    @property
    def ok(self) -> bool:
        within = self.friction_p99 <= FRICTION_P99_LIMIT and self.bound_p99 <= BOUND_P99_LIMIT
        return within and (self.mae_change is None or abs(self.mae_change) <= MAE_CHANGE_LIMIT)

    def describe(self) -> str:
        text = (
            f"on {self.frames} held-out frames: p99 |friction diff| {self.friction_p99:.4f} "
            f"(limit {FRICTION_P99_LIMIT}), p99 |bound diff| lower {self.lower_p99:.4f} upper {self.upper_p99:.4f} "
            f"(limit {BOUND_P99_LIMIT}), p99 |sigma diff| {self.sigma_p99:.4f}"
        )
        if self.mae_change is None:
            return text + "; MAE change not checked (no labels: the activation frames are a folder of images)"
        return (text + f", MAE {self.mae_fp32:.4f} -> {self.mae_int8:.4f} (change {self.mae_change:+.4f}, "
                f"limit {MAE_CHANGE_LIMIT})")


def predict(model, bevs: np.ndarray) -> dict[str, np.ndarray]:
    parts = [run_onnx(model, bevs[start:start + BATCH]) for start in range(0, len(bevs), BATCH)]
    return {name: np.concatenate([p[name] for p in parts]).astype(np.float64) for name in parts[0]}


def measure_drift(fp32_model, int8_model, bevs: np.ndarray, friction_target: np.ndarray | None = None) -> DriftReport:
    """Both models (ONNX protos or paths) on the same uint8 BEVs [N, S, S, 3]."""
    reference, quantised = predict(fp32_model, bevs), predict(int8_model, bevs)

    def p99(name: str) -> float:
        difference = np.abs(quantised[name] - reference[name])
        # A NaN from either model is a failure, never a small difference.
        return float("inf") if not np.all(np.isfinite(difference)) else float(np.percentile(difference, 99))

    mae_fp32 = mae_int8 = None
    if friction_target is not None:
        target = np.asarray(friction_target, np.float64)
        mae_fp32 = float(np.mean(np.abs(reference["friction"] - target)))
        mae_int8 = float(np.mean(np.abs(quantised["friction"] - target)))
    return DriftReport(len(bevs), p99("friction"), p99("sigma"), p99("lower"), p99("upper"), mae_fp32, mae_int8)
