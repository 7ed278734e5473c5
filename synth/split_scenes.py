"""Split scenes: roads whose left and right wheel tracks differ, or whose ROI does while the
tracks do not, for models that estimate friction per wheel track.

Four kinds, each a drive's worth of frames, mirrored left/right at random:

- `ice_track`: an ice band along one of the lane's wheel tracks, the rest dry or wet;
- `wet_dry`: the lane wet on one side of its centre, dry on the other;
- `slush_ridge`: a slush ridge between the wheel tracks, both tracks dry or wet;
- `snow_edge`: snow along the road edge outside the tracks, both tracks dry or wet.

The first two split the tracks' grip, the last two change the ROI but not the tracks (what
a per-track model must not mistake for a split). A split drive is drawn from its own random
stream, so asking for split scenes leaves every other drive of a seed as it was.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from siwnet.synth.scene import Drive, FrameSpec

SPLIT_KINDS = ("ice_track", "wet_dry", "slush_ridge", "snow_edge")
SPLIT_STATES = {"ice_track": "ice", "wet_dry": "wet", "slush_ridge": "slush", "snow_edge": "snow"}
# Intensity range of the split state: wet/dry drawn on the wetter half, so that its tracks differ clearly.
SPLIT_INTENSITY = {"ice_track": (0.0, 1.0), "wet_dry": (0.5, 1.0), "slush_ridge": (0.0, 1.0), "snow_edge": (0.0, 1.0)}

# Lateral geometry, metres from the lane centre (positive left).
ICE_TRACK_CENTRE_M = 0.8  # the lane's wheel track (ground.WHEEL_TRACKS)
ICE_HALF_WIDTH_M = 0.6
RIDGE_HALF_WIDTH_M = 0.3
SNOW_EDGE_FROM_M = 1.3
SOFT_EDGE_M = 0.06


def split_drive(drive: Drive, rng: np.random.Generator) -> tuple[Drive, float]:
    """The drive as a split scene of a random kind and side; with its split state's intensity."""
    kind = SPLIT_KINDS[int(rng.integers(len(SPLIT_KINDS)))]
    side = 1.0 if rng.random() < 0.5 else -1.0
    road_state = "dry" if kind == "wet_dry" else ("dry", "wet")[int(rng.integers(2))]
    intensity = float(rng.uniform(*SPLIT_INTENSITY[kind]))
    changed = replace(
        drive,
        road_state=road_state,
        track_state=None,
        patch_state=None,
        split=kind,
        split_side=side,
        roadside="snowbank",
    )
    return changed, intensity


def with_splits(frames: list[FrameSpec], seed: int, share: float) -> list[FrameSpec]:
    """The plan with `share` of its drives turned into split scenes (drawn per drive index)."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"split share must be in [0, 1], got {share}")
    drives: dict[int, tuple[Drive, float] | None] = {}
    planned = []
    for frame in frames:
        index = frame.drive.index
        if index not in drives:
            rng = np.random.default_rng([seed, 4, index])
            drives[index] = split_drive(frame.drive, rng) if rng.random() < share else None
        split = drives[index]
        if split is None:
            planned.append(frame)
        else:
            drive, intensity = split
            planned.append(replace(frame, drive=drive, split_intensity=intensity, track_wear=0.0, patch_fraction=0.0))
    return planned


def split_mask(kind: str, side: float, y_lane: np.ndarray) -> np.ndarray:
    """Coverage (0 ... 1) of the split state over the road, by lateral position y_lane."""
    y = side * y_lane  # mirrored: the split state's side is always positive
    if kind == "ice_track":
        mask = (ICE_HALF_WIDTH_M - np.abs(y - ICE_TRACK_CENTRE_M)) / SOFT_EDGE_M + 0.5
    elif kind == "wet_dry":
        mask = y / SOFT_EDGE_M + 0.5
    elif kind == "slush_ridge":
        mask = (RIDGE_HALF_WIDTH_M - np.abs(y_lane)) / SOFT_EDGE_M + 0.5
    elif kind == "snow_edge":
        mask = (y - SNOW_EDGE_FROM_M) / SOFT_EDGE_M + 0.5
    else:
        raise ValueError(f"unknown split kind {kind!r}")
    return np.clip(mask, 0.0, 1.0).astype(np.float32)
