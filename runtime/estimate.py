"""The one result type: a frame's friction, sigma, interval and grip, as the core, the
siwnet-infer rows, the fleet rows and the siwnet-stream records all carry it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from siwnet.model_contract import TRACK_NAMES, output_problem
from siwnet.runtime import truncnorm

NUMBER_FIELDS = ("friction", "sigma", "lower", "upper", "grip")
# Each wheel track's numbers as the outputs name them (siwnet-infer's columns, the stream's keys): no grip.
TRACK_FIELDS = tuple(f"{name}_{track}" for track in TRACK_NAMES for name in NUMBER_FIELDS[:4])


@dataclass(frozen=True)
class Estimate:
    """One frame's result: friction factor f in [0, 1], its sigma and interval, and grip."""

    friction: float
    sigma: float
    lower: float
    upper: float
    grip: float
    tracks: dict[str, Estimate] | None = None  # per wheel track, from a per-track model and camera file

    @property
    def problem(self) -> str | None:
        """Why this result must not be used (a value the contract rules out, here or in a track), or None."""
        problem = output_problem(self.friction, self.sigma, self.lower, self.upper)
        for name, track in (self.tracks or {}).items():
            if problem is None and track.problem is not None:
                problem = f"{name} wheel track: {track.problem}"
        return problem

    @property
    def valid(self) -> bool:
        """False when the model's values break the contract: the result must not be used."""
        return self.problem is None


@dataclass(frozen=True)
class Estimates:
    """A batch of results: float32 arrays of shape [N] (grip as float64 from the contract)."""

    friction: np.ndarray
    sigma: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    grip: np.ndarray
    tracks: dict[str, Estimates] | None = None

    def __len__(self) -> int:
        return len(self.friction)

    def with_sigma_scaled(self, scales: np.ndarray, level: float) -> Estimates:
        """These results with each row's sigma times its scale and the `level` interval recomputed from it
        (the closed-form truncated-normal HDI the graph computes, here in float64); rows of scale 1 as
        they are, friction and grip always. The tracks' rows take the same scales (siwnet.picture_quality)."""
        scales = np.asarray(scales, np.float64)
        rows = scales != 1.0
        if not rows.any():
            return self
        sigma = self.sigma.astype(np.float64) * np.where(rows, scales, 1.0)
        lower, upper = truncnorm.hdi(self.friction.astype(np.float64), sigma, level)
        tracks = None
        if self.tracks is not None:
            tracks = {name: track.with_sigma_scaled(scales, level) for name, track in self.tracks.items()}
        return Estimates(
            self.friction,
            np.where(rows, sigma, self.sigma).astype(np.float32),
            np.where(rows, lower, self.lower).astype(np.float32),
            np.where(rows, upper, self.upper).astype(np.float32),
            self.grip,
            tracks,
        )

    def __getitem__(self, index: int) -> Estimate:
        tracks = None if self.tracks is None else {name: track[index] for name, track in self.tracks.items()}
        return Estimate(
            float(self.friction[index]),
            float(self.sigma[index]),
            float(self.lower[index]),
            float(self.upper[index]),
            float(self.grip[index]),
            tracks,
        )


def format_number(value: float | None) -> str:
    """Shortest text that reads back to the same float32, which is what the model computes."""
    if value is None or not math.isfinite(value):
        return ""
    return np.format_float_positional(np.float32(value), unique=True, trim="-")
