"""The paper's evaluation metrics for point estimates and intervals, the static e90 baseline,
and the split-conformal sigma scale."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.runtime import truncnorm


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


def score(target, friction, lower, upper, level: float = DEFAULT_INTERVAL_LEVEL, sigma=None) -> Scores:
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


def e90_half_width(validation_target, validation_friction, level: float = DEFAULT_INTERVAL_LEVEL) -> float:
    """The static baseline's half width: the `level` quantile of absolute validation errors."""
    errors = np.abs(np.asarray(validation_friction, np.float64) - np.asarray(validation_target, np.float64))
    return float(np.quantile(errors, level))


def e90_interval(friction, half_width: float):
    """Point estimate +- the fixed half width, clamped to [0, 1]."""
    friction = np.asarray(friction, dtype=np.float64)
    return np.clip(friction - half_width, 0.0, 1.0), np.clip(friction + half_width, 0.0, 1.0)


def coverage_with_scale(target, friction, sigma, scale: float, level: float = DEFAULT_INTERVAL_LEVEL) -> float:
    lower, upper = truncnorm.hdi(np.asarray(friction, np.float64), np.asarray(sigma, np.float64) * scale, level)
    target = np.asarray(target, np.float64)
    return float(np.mean((target >= lower) & (target <= upper)))


def covering_scales(
    target,
    friction,
    sigma,
    level: float = DEFAULT_INTERVAL_LEVEL,
    low: float = 1e-3,
    high: float = 1e3,
    steps: int = 48,
) -> np.ndarray:
    """Per frame, the smallest sigma scale whose `level` HDI covers its target (inf: none up to `high`).

    The HDI grows with the scale, so one bisection on log(scale), run for all frames at
    once, finds each; the upper end of the bracket is returned, so the frame is covered at it.
    """
    target, friction, sigma = (np.asarray(v, dtype=np.float64) for v in (target, friction, sigma))

    def covers(scale):
        lower, upper = truncnorm.hdi(friction, sigma * scale, level)
        return (target >= lower) & (target <= upper)

    lo = np.full(target.shape, math.log(low))
    hi = np.full(target.shape, math.log(high))
    for _ in range(steps):
        middle = 0.5 * (lo + hi)
        inside = covers(np.exp(middle))
        hi = np.where(inside, middle, hi)
        lo = np.where(inside, lo, middle)
    scales = np.exp(hi)
    scales[covers(low)] = low
    scales[~covers(high)] = np.inf
    return scales


def conformal_rank(n: int, level: float) -> int:
    """The split-conformal rank ceil((n + 1) * level): the k-th smallest covering scale of n
    exchangeable frames covers a new frame with probability at least k / (n + 1) >= level."""
    return math.ceil(round((n + 1) * level, 9))  # round: (n + 1) * 0.9 must not become 9.000000000000002


def conformal_set_size(level: float) -> int:
    """The fewest frames for which the rank exists (k <= n): the smallest n >= level / (1 - level)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"interval level {level}: expected a probability between 0 and 1")
    n = max(1, math.floor(level / (1.0 - level)) - 1)
    while conformal_rank(n, level) > n:
        n += 1
    return n


@dataclass(frozen=True)
class ConformalScale:
    scale: float
    frames: int  # n, the conformal set's frames
    rank: int  # k: the scale is the k-th smallest covering scale
    needed: int  # the fewest frames this level allows

    def describe(self, level: float) -> str:
        return (
            f"split-conformal: covering scale of rank {self.rank} of {self.frames} "
            f"(coverage >= {level:g} on exchangeable frames; needs >= {self.needed} frames)"
        )


def conformal_sigma_scale(target, friction, sigma, level: float = DEFAULT_INTERVAL_LEVEL) -> ConformalScale:
    """The split-conformal sigma scale of a conformal set (ValueError: too few frames).

    The interval keeps its shape (the HDI of the truncated normal), only sigma is scaled.
    """
    scales = np.sort(covering_scales(target, friction, sigma, level))
    n, needed = len(scales), conformal_set_size(level)
    if n < needed:
        raise ValueError(
            f"{n} conformal-set frames are too few for a {level:g} interval: "
            f"a split-conformal sigma scale needs at least {needed}"
        )
    rank = conformal_rank(n, level)
    scale = float(scales[rank - 1])
    if not math.isfinite(scale):
        raise ValueError(f"no sigma scale up to 1000 covers {level:g} of the conformal-set frames")
    return ConformalScale(scale, n, rank, needed)
