"""Fusion along a drive: each frame's truncated normal combined with the recent ones.

Friction changes slowly while frames come many per second, so a frame's estimate is
fused with the ones before it by a Kalman filter in the untruncated space: the state is
the location mu of the friction's normal, each frame measures it as its f_hat with
variance sigma^2, and between two frames the state's variance grows by the process noise
times the seconds elapsed. The fused (mu, sigma) is truncated to [0, 1] like a frame's and
its highest-density interval taken (siwnet.runtime.truncnorm), so a fused result reads
like any other. A gap longer than the smoothing window, time running backwards or an
invalid frame restarts the filter (the invalid frame passes through unchanged). Each wheel
track of a per-track estimate is fused the same way by a filter of its own, restarted with
the whole road's, so a fused result has its tracks' numbers as a frame's does.

The process noise is the one parameter: larger values follow changes faster and fuse
fewer frames. A frame's error is far from independent of its neighbours' (same road,
same light, same blind spot), so it also keeps the fused sigma from shrinking as though
they were independent. DEFAULT_PROCESS_NOISE was chosen on synthetic validation drives
(docs/uncertainty.md); choose it on validation drives of your own camera.

    fuse = DriveFilter(window_s=10.0)
    for estimate, time in stream:
        fused = fuse.update(estimate, time)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np

from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.runtime import truncnorm
from siwnet.runtime.estimate import Estimate

DEFAULT_PROCESS_NOISE = 0.1  # friction variance per second (f units squared / s)


@dataclass
class _State:
    mu: float
    variance: float
    time: float
    frames: int


class DriveFilter:
    """Streaming fusion of per-frame estimates: update(estimate, time) -> fused estimate."""

    def __init__(
        self,
        window_s: float,
        process_noise: float = DEFAULT_PROCESS_NOISE,
        level: float = DEFAULT_INTERVAL_LEVEL,
        grip_from_friction: Callable[[float], float] | None = None,
    ):
        if not window_s > 0 or not math.isfinite(window_s):
            raise ValueError(f"smoothing window {window_s}: expected a positive number of seconds")
        if not process_noise > 0 or not math.isfinite(process_noise):
            raise ValueError(f"process noise {process_noise}: expected a positive variance per second")
        self.window_s = float(window_s)
        self.process_noise = float(process_noise)
        self.level = float(level)
        self.grip_from_friction = grip_from_friction
        self._state: _State | None = None
        self._tracks: dict[str, DriveFilter] = {}  # one per wheel track, created when a frame first has it

    @property
    def frames(self) -> int:
        """Frames fused into the latest result (0 before the first or after a reset)."""
        return self._state.frames if self._state else 0

    def reset(self) -> None:
        self._state = None
        self._tracks.clear()

    def update(self, estimate: Estimate, time: float) -> Estimate:
        if not estimate.valid or not math.isfinite(time):
            self.reset()
            return estimate
        variance = max(estimate.sigma, truncnorm.SIGMA_FLOOR) ** 2
        state = self._state
        if state is None or not 0 <= time - state.time <= self.window_s:
            self._state = _State(estimate.friction, variance, time, 1)
        else:
            gap = time - state.time
            prior = state.variance + self.process_noise * gap
            gain = prior / (prior + variance)
            self._state = _State(
                state.mu + gain * (estimate.friction - state.mu), (1.0 - gain) * prior, time, state.frames + 1
            )
        if self._state.frames == 1:
            self._tracks.clear()  # restarted: so are the tracks
        fused = self._estimate(estimate)
        if estimate.tracks is None:
            return fused
        tracks = {}
        for name, track in estimate.tracks.items():
            if name not in self._tracks:
                self._tracks[name] = DriveFilter(self.window_s, self.process_noise, self.level, self.grip_from_friction)
            tracks[name] = self._tracks[name].update(track, time)
        return replace(fused, tracks=tracks)

    def _estimate(self, frame: Estimate) -> Estimate:
        state = self._state
        assert state is not None  # update() has just set it
        if state.frames == 1:
            return frame
        mu, sigma = float(np.clip(state.mu, 0.0, 1.0)), math.sqrt(state.variance)
        lower, upper = truncnorm.hdi(np.float64(mu), np.float64(sigma), self.level)
        grip = self.grip_from_friction(mu) if self.grip_from_friction else frame.grip
        return Estimate(mu, sigma, float(lower), float(upper), float(grip))


def fuse_sequence(
    friction: Iterable[float],
    sigma: Iterable[float],
    times: Iterable[float],
    window_s: float,
    process_noise: float = DEFAULT_PROCESS_NOISE,
    level: float = DEFAULT_INTERVAL_LEVEL,
) -> tuple[np.ndarray, ...]:
    """Arrays (friction, sigma, lower, upper) of a time-ordered sequence, fused frame by frame."""
    fuse = DriveFilter(window_s, process_noise, level)
    out = []
    for f, s, t in zip(friction, sigma, times):
        lower, upper = truncnorm.hdi(np.float64(f), np.float64(s), level)
        e = fuse.update(Estimate(float(f), float(s), float(lower), float(upper), float("nan")), float(t))
        out.append((e.friction, e.sigma, e.lower, e.upper))
    return tuple(np.array(column) for column in zip(*out)) if out else tuple(np.empty(0) for _ in range(4))
