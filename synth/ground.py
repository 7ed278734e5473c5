"""The road as a texture in ground coordinates, with the grip of every texel.

The texture is a regular grid on the road plane (ISO 8855: x forward, y left, metres),
laid out like a large BEV: row 0 is the far edge, column 0 the left edge. One
homography maps it into the camera image, so everything here is plain 2-D array work
at a modest resolution. Each surface state is a look (luminance, tint, gloss) and a grip;
coverage maps say how much of each state lies on every texel, and the same maps blend
both the look and the grip, so what the camera sees and what the sensor reports agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from siwnet.synth.lighting import Palette, haze_colour
from siwnet.synth.noise import coverage_mask, fractal_noise, value_noise
from siwnet.synth.scene import FrameSpec, Vehicle, state_grip
from siwnet.synth.split_scenes import SPLIT_STATES, split_mask

# Lane geometry (metres, lateral, relative to the ego lane's centre, positive left).
LANE_WIDTH = 3.5
RIGHT_EDGE_LINE = -LANE_WIDTH / 2
CENTRE_LINE = LANE_WIDTH / 2
LEFT_EDGE_LINE = 1.5 * LANE_WIDTH
SHOULDER = 0.45
LINE_WIDTH = 0.12
DASH_M, DASH_PERIOD_M = 3.0, 12.0  # centre line: 3 m of paint every 12 m
WHEEL_TRACKS = (-0.8, 0.8)  # tyre track centres, half the track width of a car apart
WHEEL_TRACK_HALF_WIDTH = 0.30

# Per-state look: tint (RGB multipliers of the luminance) and gloss (mirror reflectance).
TINTS = {
    "asphalt": (1.0, 0.99, 0.97),
    "dry": (1.0, 0.99, 0.97),
    "wet": (0.98, 0.99, 1.0),
    "slush": (1.01, 0.99, 0.95),
    "snow": (0.97, 0.99, 1.03),
    "ice": (0.93, 1.0, 1.09),
    "snowbank": (0.96, 0.99, 1.04),
    "gravel": (1.08, 0.98, 0.80),
}


@dataclass(frozen=True)
class GroundGrid:
    """A texture grid on the road plane; texel (col, row) centres sit at
    x = x_far - row * dx, y = y_left - col * dy."""

    x_near: float
    x_far: float
    y_left: float
    y_right: float
    dx: float
    dy: float

    @property
    def rows(self) -> int:
        return int(round((self.x_far - self.x_near) / self.dx)) + 1

    @property
    def cols(self) -> int:
        return int(round((self.y_left - self.y_right) / self.dy)) + 1

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def ground_from_texture(self) -> np.ndarray:
        return np.array([[0.0, -self.dx, self.x_far], [-self.dy, 0.0, self.y_left], [0.0, 0.0, 1.0]])

    @property
    def x(self) -> np.ndarray:
        """Forward distance of each row, shape (rows, 1)."""
        return (self.x_far - self.dx * np.arange(self.rows, dtype=np.float32))[:, None]

    @property
    def y(self) -> np.ndarray:
        """Lateral position of each column, shape (1, cols)."""
        return (self.y_left - self.dy * np.arange(self.cols, dtype=np.float32))[None, :]

    def cells(self, along_m: float, across_m: float) -> tuple[float, float]:
        """A feature size in metres as (rows, cols) texels."""
        return (along_m / self.dx, across_m / self.dy)


@dataclass
class GroundLayers:
    planes: tuple[np.ndarray, np.ndarray, np.ndarray]  # R, G, B (rows, cols) float32, display units before exposure
    grip: np.ndarray  # (rows, cols) float32 grip factor of the road surface
    coverage: dict[str, np.ndarray]  # state -> (rows, cols) float32 weight; weights sum to 1
    shadow: np.ndarray  # (rows, cols) float32, 1 where the sun is blocked
    far_profile: np.ndarray  # (cols, 3) float32: lit colour of the farthest rows before fog, for the distance beyond


@dataclass(frozen=True)
class _Fields:
    """Random fields shared by the state looks of one frame."""

    grain: np.ndarray
    blotch: np.ndarray
    clumps: np.ndarray
    streak: np.ndarray
    puddles: np.ndarray
    band: np.ndarray
    core: np.ndarray
    road: np.ndarray


def draw_ground(
    grid: GroundGrid,
    spec: FrameSpec,
    rng: np.random.Generator,
    palette: Palette,
    fresnel: np.ndarray,
    distance: np.ndarray,
) -> GroundLayers:
    """The road texture of one frame; `fresnel` and `distance` are per-texel view terms
    (mirror reflectance of water, metres from the camera) of this grid and camera."""
    drive = spec.drive
    shape = grid.shape
    x, y = grid.x, grid.y
    y_lane = y - np.float32(drive.lane_offset_m)

    fields = _random_fields(grid, rng, y_lane)
    asphalt = _asphalt(grid, rng, fields, y_lane, x, drive.asphalt_grey)

    coverage = _coverage(grid, rng, spec, fields)
    gloss = np.zeros(shape, np.float32)
    grip = np.zeros(shape, np.float32)
    planes = [np.zeros(shape, np.float32) for _ in range(3)]  # RGB, kept planar for speed
    intensities = {drive.road_state: spec.intensity}
    if drive.track_state:
        intensities.setdefault(drive.track_state, spec.track_intensity)
    if drive.patch_state:
        intensities.setdefault(drive.patch_state, spec.patch_intensity)
    if drive.split:
        intensities[SPLIT_STATES[drive.split]] = spec.split_intensity
    for state, weight in coverage.items():
        look_luminance, look_gloss, look_grip = STATE_LOOKS[state](
            asphalt, intensities[state], fields, drive.asphalt_grey
        )
        weighted = weight * look_luminance
        for plane, tint in zip(planes, TINTS[state]):
            plane += np.float32(tint) * weighted
        gloss += weight * look_gloss
        grip += weight * look_grip

    # Beyond the shoulders: snowbanks or gravel, which hold no grip label.
    road = fields.road
    roadside, roadside_tint = _roadside(drive.roadside, fields)
    roadside *= 1.0 - road
    for plane, tint in zip(planes, roadside_tint):
        plane *= road
        plane += np.float32(tint) * roadside
    gloss *= road

    shadow = _shadows(grid, rng, spec, x, y) if palette.direct > 0 else np.zeros(shape, np.float32)
    light = np.float32(palette.ambient) + np.float32(palette.direct) * (1.0 - shadow)
    if palette.headlights > 0:
        light = light + np.float32(palette.headlights) * _headlight_pool(x, y)
    if spec.vehicle is not None:
        light = light * (1.0 - 0.65 * _vehicle_shadow(grid, spec.vehicle, x, y))

    reflection = gloss * fresnel
    reflection *= np.float32(palette.reflection) * (0.8 + 0.4 * fields.streak)
    clear = np.exp(-distance / np.float32(drive.fog_visibility_m))
    haze = haze_colour(palette)
    far_rows = max(1, int(round(10.0 / grid.dx)))
    far_profile = np.zeros((grid.cols, 3), np.float32)
    for channel, plane in enumerate(planes):
        plane *= light
        plane += reflection * np.float32(palette.horizon[channel])
        far_profile[:, channel] = plane[:far_rows].mean(axis=0)
        # Fog: the colour fades into the haze with distance.
        plane -= haze[channel]
        plane *= clear
        plane += haze[channel]
    return GroundLayers(planes=tuple(planes), grip=grip, coverage=coverage, shadow=shadow, far_profile=far_profile)


def wheel_track_weight(y_lane: np.ndarray) -> np.ndarray:
    """1 inside the ego lane's two wheel tracks, 0 outside (soft 6 cm edges)."""
    return np.clip((WHEEL_TRACK_HALF_WIDTH - _track_distance(y_lane)) / 0.06 + 0.5, 0.0, 1.0).astype(np.float32)


def _track_distance(y_lane: np.ndarray) -> np.ndarray:
    return np.minimum(np.abs(y_lane - WHEEL_TRACKS[0]), np.abs(y_lane - WHEEL_TRACKS[1]))


def marking_lines(y_lane: np.ndarray, x: np.ndarray, dash_phase: float, dy: float) -> np.ndarray:
    """Paint coverage 0 ... 1: solid edge lines, dashed centre line."""

    def line(centre: float) -> np.ndarray:
        return np.clip((LINE_WIDTH / 2 - np.abs(y_lane - centre)) / dy + 0.5, 0.0, 1.0)

    dashes = (np.mod(x + dash_phase, DASH_PERIOD_M) < DASH_M).astype(np.float32)
    return np.maximum(np.maximum(line(RIGHT_EDGE_LINE), line(LEFT_EDGE_LINE)), line(CENTRE_LINE) * dashes)


def _random_fields(grid: GroundGrid, rng, y_lane: np.ndarray) -> _Fields:
    shape = grid.shape
    # Uniform noise scaled to unit variance: as good as Gaussian for grain, and cheaper.
    grain = rng.random(shape, dtype=np.float32)
    grain -= 0.5
    grain *= np.float32(12**0.5)
    blotch = value_noise(rng, shape, grid.cells(2.5, 1.2))
    clumps = fractal_noise(rng, shape, grid.cells(0.5, 0.3), octaves=3)
    streak = value_noise(rng, shape, grid.cells(3.0, 0.12))
    puddles = fractal_noise(rng, shape, grid.cells(1.6, 0.8), octaves=3)
    # Tracks wander a little sideways along the road.
    wander = value_noise(rng, (grid.rows, 1), (8.0 / grid.dx, 1.0)) - 0.5
    y_tracks = y_lane - 0.15 * wander
    band = wheel_track_weight(y_tracks)
    # 1 on a track's centre line, falling to 0 at its edges: tyres wear the middle first.
    core = np.clip(1.0 - _track_distance(y_tracks) / WHEEL_TRACK_HALF_WIDTH, 0.0, 1.0).astype(np.float32)
    edge = value_noise(rng, (grid.rows, 1), (4.0 / grid.dx, 1.0)) - 0.5
    right = RIGHT_EDGE_LINE - SHOULDER + 0.15 * edge
    left = LEFT_EDGE_LINE + SHOULDER - 0.15 * edge
    road = np.clip(np.minimum(y_lane - right, left - y_lane) / 0.1 + 0.5, 0.0, 1.0).astype(np.float32)
    return _Fields(grain, blotch, clumps, streak, puddles, band, core, road)


def _asphalt(grid: GroundGrid, rng, fields: _Fields, y_lane, x, grey: float) -> np.ndarray:
    """Bare road luminance: aggregate grain, patch repairs, lane markings."""
    asphalt = np.float32(grey) + 0.035 * fields.grain + 0.06 * (fields.blotch - 0.5)
    paint = marking_lines(y_lane, x, float(rng.uniform(0, DASH_PERIOD_M)), grid.dy)
    paint = paint * (0.8 + 0.2 * fields.clumps)  # worn paint
    return asphalt + paint * (np.float32(0.82) - asphalt)


def _coverage(grid: GroundGrid, rng, spec: FrameSpec, fields: _Fields) -> dict[str, np.ndarray]:
    """Weight of each present state on every texel: road state, worn wheel tracks, patches."""
    drive = spec.drive
    shape = grid.shape
    patches = np.zeros(shape, np.float32)
    if drive.patch_state and spec.patch_fraction > 0:
        field = fractal_noise(rng, shape, grid.cells(3.0, 1.5), octaves=2)
        patches = coverage_mask(field, spec.patch_fraction, softness=0.05, within=fields.road)
    worn = np.zeros(shape, np.float32)
    if drive.track_state and spec.track_wear > 0:
        # Wear runs in long strips along the tracks, widest where the tyres run.
        field = 0.6 * fields.core + 0.4 * fractal_noise(rng, shape, grid.cells(2.5, 0.2), octaves=3)
        worn = fields.band * coverage_mask(field, spec.track_wear, softness=0.05, within=fields.band)
        worn *= 1.0 - patches
    coverage = {drive.road_state: 1.0 - patches - worn}
    split_state, split = None, np.zeros(shape, np.float32)
    if drive.split:
        split_state = SPLIT_STATES[drive.split]
        lateral = split_mask(drive.split, drive.split_side, grid.y - np.float32(drive.lane_offset_m))
        split = (np.broadcast_to(lateral, shape) * coverage[drive.road_state]).astype(np.float32)
        coverage[drive.road_state] = coverage[drive.road_state] - split
    for state, weight in ((drive.track_state, worn), (drive.patch_state, patches), (split_state, split)):
        if state:
            coverage[state] = coverage[state] + weight if state in coverage else weight
    return coverage


# --- surface state looks: (asphalt luminance, intensity, fields, asphalt grey) -> (luminance, gloss, grip)


def _dry(asphalt, u, fields: _Fields, grey):
    salt = np.float32(0.10 * u)  # road salt whitens a dry surface and costs a little grip
    return asphalt * (1 - salt) + salt * 0.72, np.float32(0.02), np.float32(state_grip("dry", u))


def _wet(asphalt, u, fields: _Fields, grey):
    # Water darkens asphalt and collects as puddles in the rutted wheel tracks.
    puddle = coverage_mask(fields.puddles + 0.35 * fields.band, 0.03 + 0.40 * u * u, softness=0.03, within=fields.road)
    film = np.float32(0.62 - 0.22 * u)
    luminance = asphalt * film * (1.0 - 0.5 * puddle)
    base_gloss = np.float32(0.35 + 0.35 * u)
    gloss = base_gloss + (0.95 - base_gloss) * puddle
    return luminance, gloss, np.float32(state_grip("wet", u)) - 0.05 * puddle


def _slush(asphalt, u, fields: _Fields, grey):
    # Lumps of grey-brown slush in dark water; more lumps, less grip.
    lumps = coverage_mask(fields.clumps, 0.35 + 0.5 * u, softness=0.06, within=fields.road)
    slush = 0.62 + 0.04 * fields.grain + 0.16 * (fields.clumps - 0.5)
    water = asphalt * np.float32(0.55)
    luminance = water + 0.9 * lumps * (slush - water)
    gloss = 0.08 + 0.32 * (1.0 - lumps)
    return luminance, gloss, np.float32(state_grip("slush", u))


def _snow(asphalt, u, fields: _Fields, grey):
    # Compacted snow (u = 0) is greyer and smoother than fresh loose snow (u = 1).
    snow = np.float32(0.70 + 0.20 * u) + 0.03 * fields.grain + np.float32(0.06 + 0.10 * u) * (fields.clumps - 0.5)
    opacity = np.float32(0.9 + 0.1 * u)
    return asphalt + opacity * (snow - asphalt), np.float32(0.04), np.float32(state_grip("snow", u))


def _ice(asphalt, u, fields: _Fields, grey):
    # A smooth glossy sheet: the grain is filled in, a whitish veil streaked along the road.
    smooth = np.float32(grey) + 0.3 * (asphalt - np.float32(grey))
    veil = 0.56 + 0.08 * (fields.streak - 0.5) + 0.01 * fields.grain
    opacity = np.float32(0.30 + 0.35 * u)
    dark = smooth * np.float32(0.6)
    return dark + opacity * (veil - dark), np.float32(0.5 + 0.4 * u), np.float32(state_grip("ice", u))


STATE_LOOKS = {"dry": _dry, "wet": _wet, "slush": _slush, "snow": _snow, "ice": _ice}


def _roadside(kind: str, fields: _Fields) -> tuple[np.ndarray, tuple[float, float, float]]:
    if kind == "snowbank":
        return 0.80 + 0.12 * (fields.clumps - 0.5) + 0.02 * fields.grain, TINTS["snowbank"]
    return 0.30 + 0.10 * (fields.clumps - 0.5) + 0.04 * fields.grain, TINTS["gravel"]


def _shadows(grid: GroundGrid, rng, spec: FrameSpec, x, y) -> np.ndarray:
    """Shadows of roadside trees: thin trunk shadows across the road and a forest edge."""
    scale = 4  # drawn at a quarter of the texture resolution, then smoothed
    rows, cols = (grid.rows + scale - 1) // scale, (grid.cols + scale - 1) // scale
    mask = np.zeros((rows, cols), np.uint8)
    texture_from_ground = np.linalg.inv(grid.ground_from_texture)
    angle = np.radians(spec.drive.sun_azimuth_deg)
    across = np.array([np.sin(angle), np.cos(angle)])  # shadow direction on the road (x, y)
    along = np.array([across[1], -across[0]])

    def fill(corners_ground: np.ndarray) -> None:
        points = np.hstack([corners_ground, np.ones((len(corners_ground), 1))]) @ texture_from_ground.T
        cv2.fillPoly(mask, [np.round(points[:, :2] / scale).astype(np.int32)], 255)

    for _ in range(int(rng.poisson(5))):
        centre = np.array([rng.uniform(grid.x_near, grid.x_far), 0.0])
        half_width = rng.uniform(0.15, 0.5)
        fill(
            np.array(
                [centre + s * 20 * across + t * half_width * along for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            )
        )
    if rng.random() < 0.6:
        # A forest edge shading one side of the road, its border ragged along the road.
        side = 1.0 if rng.random() < 0.5 else -1.0
        edge_y = side * rng.uniform(-1.0, 5.0)
        xs = np.linspace(grid.x_near, grid.x_far, 24)
        border = edge_y + rng.uniform(-0.8, 0.8, size=xs.size)
        far_side = side * 30.0
        polygon = np.vstack([np.stack([xs, border], axis=1), [[grid.x_far, far_side], [grid.x_near, far_side]]])
        fill(polygon)
    soft = cv2.GaussianBlur(mask, (0, 0), 1.2)
    shadow = cv2.resize(soft, (grid.cols, grid.rows), interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255.0
    return shadow * np.float32(rng.uniform(0.8, 1.0))


def _headlight_pool(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Low beams: brightest some 12 m ahead, fading to the sides and into the distance."""
    return np.exp(-(((x - 12.0) / 11.0) ** 2)) * np.exp(-((y / 4.5) ** 2))


def _vehicle_shadow(grid: GroundGrid, vehicle: Vehicle, x, y) -> np.ndarray:
    """The darker road under a vehicle ahead (1 beneath it, soft edges)."""
    along = np.clip(np.minimum(x - (vehicle.distance_m - 0.2), (vehicle.distance_m + vehicle.length_m) - x) / 0.4, 0, 1)
    across = np.clip((vehicle.width_m / 2 + 0.15 - np.abs(y - vehicle.lateral_m)) / 0.3, 0, 1)
    return (along * across).astype(np.float32)
