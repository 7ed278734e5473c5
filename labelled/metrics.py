"""The paper's evaluation metrics for point estimates and intervals, and the static e90 baseline."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from siwnet.labelled import truncnorm


@dataclass(frozen=True)
class Scores:
    mae: float
    rmse: float
    interval_score: float  # mean, at the interval's level
    crps: float | None  # mean; None where the method gives no distribution
    coverage: float  # share of targets inside the interval
    width: float  # mean interval width

    def as_dict(self) -> dict:
        return asdict(self)


def score(target, friction, lower, upper, level: float = 0.9, sigma=None) -> Scores:
    target, friction, lower, upper = (np.asarray(v, dtype=np.float64) for v in (target, friction, lower, upper))
    error = friction - target
    crps = None
    if sigma is not None:
        crps = float(np.mean(truncnorm.crps(target, friction, np.asarray(sigma, dtype=np.float64))))
    return Scores(
        mae=float(np.mean(np.abs(error))),
        rmse=float(np.sqrt(np.mean(error**2))),
        interval_score=float(np.mean(truncnorm.interval_score(target, lower, upper, level))),
        crps=crps,
        coverage=float(np.mean((target >= lower) & (target <= upper))),
        width=float(np.mean(upper - lower)),
    )


def e90_half_width(validation_target, validation_friction, level: float = 0.9) -> float:
    """The static baseline's half width: the `level` quantile of absolute validation errors."""
    errors = np.abs(np.asarray(validation_friction, np.float64) - np.asarray(validation_target, np.float64))
    return float(np.quantile(errors, level))


def e90_interval(friction, half_width: float):
    """Point estimate +- the fixed half width, clamped to [0, 1]."""
    friction = np.asarray(friction, dtype=np.float64)
    return np.clip(friction - half_width, 0.0, 1.0), np.clip(friction + half_width, 0.0, 1.0)


def coverage_with_scale(target, friction, sigma, scale: float, level: float = 0.9) -> float:
    lower, upper = truncnorm.hdi(np.asarray(friction, np.float64), np.asarray(sigma, np.float64) * scale, level)
    target = np.asarray(target, np.float64)
    return float(np.mean((target >= lower) & (target <= upper)))


def fit_sigma_scale(target, friction, sigma, level: float = 0.9, low: float = 1e-2, high: float = 1e2) -> float:
    """Smallest sigma scale whose `level` interval covers at least `level` of the targets.

    Coverage grows with the scale (wider intervals), so a bisection on log(scale) finds it.
    """
    if coverage_with_scale(target, friction, sigma, high, level) < level:
        return high
    if coverage_with_scale(target, friction, sigma, low, level) >= level:
        return low
    for _ in range(60):
        middle = float(np.sqrt(low * high))
        if coverage_with_scale(target, friction, sigma, middle, level) >= level:
            high = middle
        else:
            low = middle
    return high
