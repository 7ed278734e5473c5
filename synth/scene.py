"""What a synthetic frame shows: surface states and their grip, drives, lighting, a vehicle ahead.

A *drive* is a run of consecutive frames with shared conditions (road state, lighting,
camera exposure, lane position, vehicle ahead), one `group` and increasing timestamps;
its slowly varying quantities (how wet, how worn the tracks are) drift from frame to
frame. The plan of all frames is drawn up front from the seed, so any frame can be
drawn on its own, in any process, and come out the same.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from datetime import datetime, timedelta, timezone

import numpy as np

SURFACE_STATES = ("dry", "wet", "slush", "snow", "ice")
LIGHTINGS = ("overcast", "sunny", "dusk")

# Grip factor of each state as a function of its intensity u in [0, 1] (how wet, how deep
# the slush, how loose the snow, how polished the ice): grip = high - (high - low) * u.
# The ranges follow what optical road sensors report for these states.
GRIP_RANGES = {
    "dry": (0.82, 0.77),
    "wet": (0.74, 0.58),
    "slush": (0.54, 0.38),
    "snow": (0.46, 0.28),
    "ice": (0.25, 0.09),
}

# What tyres wear a covered road down to in the wheel tracks, per road state.
TRACK_STATES = {
    "dry": (None,),
    "wet": (None,),
    "slush": ("wet",),
    "snow": ("wet", "slush", "ice"),
    "ice": (None, "wet"),
}
# Patches of another state scattered over the road, per road state.
PATCH_STATES = {
    "dry": (None, "wet"),
    "wet": (None, "slush", "ice"),
    "slush": (None, "snow"),
    "snow": (None, "ice"),
    "ice": (None, "snow"),
}

VEHICLE_COLOURS = {
    "white": (0.86, 0.87, 0.88),
    "silver": (0.62, 0.64, 0.66),
    "grey": (0.38, 0.39, 0.41),
    "black": (0.07, 0.07, 0.08),
    "blue": (0.10, 0.16, 0.34),
    "red": (0.52, 0.07, 0.06),
}

# Sensor: grip is reported to two decimals, with noise and a per-drive offset.
SENSOR_NOISE = 0.02
SENSOR_BIAS = 0.01
FRAME_INTERVAL_S = (1.0, 3.0)
DRIVE_GAP_S = (900.0, 7200.0)
DRIVE_FRAMES = (4, 13)  # frames per drive, low inclusive, high exclusive
EPOCH = datetime(2025, 1, 6, 6, 0, tzinfo=timezone.utc)


def state_grip(state: str, intensity: float | np.ndarray) -> float | np.ndarray:
    high, low = GRIP_RANGES[state]
    return high - (high - low) * intensity


@dataclass(frozen=True)
class Vehicle:
    """A vehicle ahead in the ego lane (metres, ISO 8855 ground axes)."""

    distance_m: float  # to its rear face
    lateral_m: float  # its centre line, positive left
    width_m: float
    height_m: float
    length_m: float
    colour: str


@dataclass(frozen=True)
class Drive:
    """Conditions shared by the frames of one drive."""

    index: int
    group: str
    road_state: str
    track_state: str | None
    patch_state: str | None
    lighting: str
    exposure: float  # camera gain after auto exposure
    gamma: float  # camera tone curve
    fog_visibility_m: float
    asphalt_grey: float
    roadside: str  # "snowbank" or "gravel"
    lane_offset_m: float  # lane centre relative to the camera, positive left
    sun_azimuth_deg: float  # direction shadows fall across the road
    sensor_bias: float
    vehicle_colour: str | None  # None: no vehicle ahead in this drive
    vehicle_size: tuple[float, float, float] = (1.8, 1.5, 4.5)  # width, height, length
    split: str | None = None  # a split scene's kind (split_scenes.py), None for an ordinary road
    split_side: float = 1.0  # +1: the split state lies on the left, -1: on the right


@dataclass(frozen=True)
class FrameSpec:
    """Everything needed to draw one frame; the rest comes from `seed` alone."""

    index: int
    drive: Drive
    timestamp: float  # seconds since the epoch
    seed: tuple[int, ...]
    intensity: float  # of the road state
    track_intensity: float
    patch_intensity: float
    track_wear: float  # fraction of the wheel tracks worn down to track_state
    patch_fraction: float  # fraction of the road under patch_state
    exposure_jitter: float
    vehicle: Vehicle | None
    label_noise: float  # the sensor's noise on this frame (before rounding)
    split_intensity: float = 0.5  # of a split scene's state

    @property
    def group(self) -> str:
        return self.drive.group

    @property
    def iso_timestamp(self) -> str:
        moment = datetime.fromtimestamp(self.timestamp, tz=timezone.utc)
        return moment.isoformat(timespec="milliseconds")


def plan_frames(count: int, seed: int, drive_frames: int | None = None) -> list[FrameSpec]:
    """The first `count` frames of the data set of `seed`.

    Drives are drawn one after another, so a smaller count gives a prefix of a larger one.
    `drive_frames` fixes the frames per drive (default: 4 ... 12 at random); 1 makes
    every frame a drive of its own, for small sets that should show much variety.
    """
    if count < 0:
        raise ValueError(f"frame count must be >= 0, got {count}")
    if drive_frames is not None and drive_frames < 1:
        raise ValueError(f"frames per drive must be >= 1, got {drive_frames}")
    plan_rng = np.random.default_rng([seed, 0])
    day_offset = timedelta(days=int(seed) % 3650)
    clock = (EPOCH + day_offset).timestamp()
    frames: list[FrameSpec] = []
    drive_index = 0
    while len(frames) < count:
        length = int(plan_rng.integers(*DRIVE_FRAMES))
        length = drive_frames if drive_frames is not None else length
        clock += float(plan_rng.uniform(*DRIVE_GAP_S))
        drive_rng = np.random.default_rng([seed, 1, drive_index])
        drive = sample_drive(drive_rng, drive_index, seed)
        for frame in _drive_frames(drive_rng, drive, length, clock, seed, first_index=len(frames)):
            if len(frames) < count:
                frames.append(frame)
            clock = frame.timestamp
        drive_index += 1
    return frames


def sample_drive(rng: np.random.Generator, index: int, seed: int) -> Drive:
    road_state = SURFACE_STATES[int(rng.integers(len(SURFACE_STATES)))]
    lighting = LIGHTINGS[int(rng.choice(len(LIGHTINGS), p=[0.5, 0.25, 0.25]))]
    exposure = {"overcast": (0.9, 1.1), "sunny": (0.78, 0.95), "dusk": (1.3, 1.8)}[lighting]
    has_vehicle = rng.random() < 0.3
    colour = list(VEHICLE_COLOURS)[int(rng.integers(len(VEHICLE_COLOURS)))]
    van = rng.random() < 0.3
    size = (
        (float(rng.uniform(1.95, 2.05)), float(rng.uniform(1.9, 2.3)), 5.5)
        if van
        else (float(rng.uniform(1.72, 1.85)), float(rng.uniform(1.4, 1.55)), 4.5)
    )
    return Drive(
        index=index,
        group=f"s{seed}d{index:05d}",
        road_state=road_state,
        track_state=_choice(rng, TRACK_STATES[road_state]),
        patch_state=_choice(rng, PATCH_STATES[road_state]),
        lighting=lighting,
        exposure=float(rng.uniform(*exposure)),
        gamma=float(rng.uniform(0.9, 1.1)),
        fog_visibility_m=float(rng.uniform(80.0, 400.0)),
        asphalt_grey=float(rng.uniform(0.30, 0.42)),
        roadside="snowbank" if road_state != "dry" or rng.random() < 0.5 else "gravel",
        lane_offset_m=float(rng.uniform(-0.3, 0.3)),
        sun_azimuth_deg=float(rng.uniform(-70.0, 70.0)),
        sensor_bias=float(rng.normal(0.0, SENSOR_BIAS)),
        vehicle_colour=colour if has_vehicle else None,
        vehicle_size=size,
    )


def make_frame(
    drive: Drive,
    index: int = 0,
    seed: int = 0,
    intensity: float = 0.5,
    track_intensity: float = 0.5,
    patch_intensity: float = 0.5,
    track_wear: float = 0.0,
    patch_fraction: float = 0.0,
    vehicle: Vehicle | None = None,
    timestamp: float | None = None,
) -> FrameSpec:
    """One frame with the given conditions (for tests and pictures); noise-free label."""
    return FrameSpec(
        index=index,
        drive=drive,
        timestamp=EPOCH.timestamp() if timestamp is None else timestamp,
        seed=(seed, 2, index),
        intensity=intensity,
        track_intensity=track_intensity,
        patch_intensity=patch_intensity,
        track_wear=track_wear,
        patch_fraction=patch_fraction,
        exposure_jitter=1.0,
        vehicle=vehicle,
        label_noise=0.0,
    )


def plain_drive(road_state: str = "dry", lighting: str = "overcast", **changes) -> Drive:
    """A drive with neutral conditions: centred lane, no vehicle, no track or patch states."""
    drive = Drive(
        index=0,
        group="plain",
        road_state=road_state,
        track_state=None,
        patch_state=None,
        lighting=lighting,
        exposure=1.0,
        gamma=1.0,
        fog_visibility_m=400.0,
        asphalt_grey=0.36,
        roadside="snowbank",
        lane_offset_m=0.0,
        sun_azimuth_deg=30.0,
        sensor_bias=0.0,
        vehicle_colour=None,
    )
    return replace(drive, **changes)


def _drive_frames(rng, drive: Drive, length: int, clock: float, seed: int, first_index: int):
    intensity = float(rng.uniform(0, 1))
    track_intensity = float(rng.uniform(0, 1))
    patch_intensity = float(rng.uniform(0, 1))
    track_wear = float(rng.uniform(0.15, 0.85)) if drive.track_state else 0.0
    patch_fraction = float(rng.uniform(0.05, 0.35)) if drive.patch_state else 0.0
    distance = float(rng.uniform(8.0, 22.0))
    lateral = float(rng.uniform(-0.5, 0.5))
    for k in range(length):
        clock += float(rng.uniform(*FRAME_INTERVAL_S))
        vehicle = None
        if drive.vehicle_colour is not None:
            width, height, length_m = drive.vehicle_size
            vehicle = Vehicle(distance, drive.lane_offset_m + lateral, width, height, length_m, drive.vehicle_colour)
        yield FrameSpec(
            index=first_index + k,
            drive=drive,
            timestamp=clock,
            seed=(seed, 3, first_index + k),
            intensity=intensity,
            track_intensity=track_intensity,
            patch_intensity=patch_intensity,
            track_wear=track_wear,
            patch_fraction=patch_fraction,
            exposure_jitter=float(rng.uniform(0.94, 1.06)),
            vehicle=vehicle,
            label_noise=float(rng.normal(0.0, SENSOR_NOISE)),
        )
        # Conditions drift between frames; the vehicle ahead keeps roughly its distance.
        intensity = _drift(rng, intensity, 0.05, 0.0, 1.0)
        track_intensity = _drift(rng, track_intensity, 0.05, 0.0, 1.0)
        patch_intensity = _drift(rng, patch_intensity, 0.05, 0.0, 1.0)
        if drive.track_state:
            track_wear = _drift(rng, track_wear, 0.05, 0.1, 0.9)
        if drive.patch_state:
            patch_fraction = _drift(rng, patch_fraction, 0.03, 0.03, 0.4)
        distance = _drift(rng, distance, 1.5, 7.0, 26.0)
        lateral = _drift(rng, lateral, 0.1, -0.6, 0.6)


def _drift(rng, value: float, step: float, low: float, high: float) -> float:
    return float(np.clip(value + rng.normal(0.0, step), low, high))


def _choice(rng, options: tuple):
    return options[int(rng.integers(len(options)))]
