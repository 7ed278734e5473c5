"""One synthetic frame: road texture through the camera, sky, vehicle ahead, and its grip label.

Layers, back to front, each placed with one cv2.warpPerspective: the sky picture, a
coarse layer carrying the road into the haze, the detailed road texture. Then the
vehicle ahead, the camera's tone curve and, for a lens that distorts, one remap.
The label is read off the same texture, sampled where the BEV's pixels lie: the
grip in the wheel tracks inside the ROI, plus the sensor's noise.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from siwnet.calibration.wheel_tracks import column_weights, track_columns
from siwnet.model_contract import GRIP_RANGE
from siwnet.synth.ground import GroundLayers, draw_ground, wheel_track_weight
from siwnet.synth.lighting import PALETTES, haze_colour, sky_image, tone_table
from siwnet.synth.scene import Drive, FrameSpec
from siwnet.synth.vehicle import draw_vehicle
from siwnet.synth.view import CameraView


@dataclass
class DrawnFrame:
    image: np.ndarray  # BGR uint8, the calibration's frame size
    grip: float  # the sensor's reading: clean grip plus noise, two decimals, clipped to the range
    clean_grip: float  # mean grip of the wheel tracks in the ROI
    metadata: dict


class FrameDrawer:
    """Draws frames for one camera; keeps the sky picture of the latest drives."""

    def __init__(self, view: CameraView, track_labels: bool = False):
        """track_labels: also label each wheel track of the camera file (grip_left, grip_right)."""
        self.view = view
        self.track_labels = track_labels
        self._sky = lru_cache(maxsize=4)(self._draw_sky)

    def draw(self, spec: FrameSpec) -> DrawnFrame:
        view = self.view
        drive = spec.drive
        palette = PALETTES[drive.lighting]
        rng = np.random.default_rng(list(spec.seed))

        ground = draw_ground(view.grid, spec, rng, palette, view.fresnel, view.distance)
        exposure = drive.exposure
        image = self._sky(drive).copy()
        far = _far_layer(view, ground, drive, palette)
        cv2.warpPerspective(
            _to_bgr8(far, exposure),
            view.image_from_far_texture,
            (view.width, view.height),
            dst=image,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )
        cv2.warpPerspective(
            _to_bgr8(ground.planes, exposure),
            view.image_from_texture,
            (view.width, view.height),
            dst=image,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )
        hidden = np.zeros((view.height, view.width), np.uint8)
        if spec.vehicle is not None:
            draw_vehicle(image, hidden, view, spec.vehicle, palette, exposure)
        image = cv2.LUT(image, tone_table(drive.gamma, spec.exposure_jitter))
        if view.frame_map is not None:
            image = cv2.remap(image, *view.frame_map, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

        clean_grip, coverage, roi = _read_roi(view, ground, drive, hidden)
        grip = sensor_reading(clean_grip, spec)
        track_grip = _read_tracks(view, ground) if self.track_labels else None
        metadata = {
            "index": spec.index,
            "group": drive.group,
            "timestamp": spec.iso_timestamp,
            "grip": grip,
            "clean_grip": round(clean_grip, 4),
            "road_state": drive.road_state,
            "track_state": drive.track_state,
            "patch_state": drive.patch_state,
            "intensity": round(spec.intensity, 3),
            "track_wear": round(spec.track_wear, 3),
            "patch_fraction": round(spec.patch_fraction, 3),
            "track_coverage": {state: round(value, 3) for state, value in coverage.items()},
            "occlusion": round(roi["occlusion"], 4),
            "track_occlusion": round(roi["track_occlusion"], 4),
            "lighting": {
                "kind": drive.lighting,
                "exposure": round(drive.exposure * spec.exposure_jitter, 3),
                "gamma": round(drive.gamma, 3),
                "shadow_fraction": round(roi["shadow"], 3),
                "fog_visibility_m": round(drive.fog_visibility_m, 1),
            },
            "vehicle": None
            if spec.vehicle is None
            else {
                "distance_m": round(spec.vehicle.distance_m, 2),
                "lateral_m": round(spec.vehicle.lateral_m, 2),
                "colour": spec.vehicle.colour,
            },
            "lane_offset_m": round(drive.lane_offset_m, 3),
        }
        if track_grip is not None:
            # Per wheel track of the camera file: the sensor's reading there, the clean grip, the scene.
            metadata["split"] = (
                None
                if drive.split is None
                else {"kind": drive.split, "side": "left" if drive.split_side > 0 else "right"}
            )
            for name, clean in track_grip.items():
                metadata[f"grip_{name}"] = sensor_reading(clean, spec)
                metadata[f"clean_grip_{name}"] = round(clean, 4)
        return DrawnFrame(image=image, grip=grip, clean_grip=clean_grip, metadata=metadata)

    def label(self, spec: FrameSpec) -> tuple[float, float, dict[str, float]]:
        """The frame's (grip, clean grip, wheel-track coverage) without drawing the image."""
        rng = np.random.default_rng(list(spec.seed))
        ground = draw_ground(
            self.view.grid, spec, rng, PALETTES[spec.drive.lighting], self.view.fresnel, self.view.distance
        )
        hidden = np.zeros((self.view.height, self.view.width), np.uint8)
        clean_grip, coverage, _ = _read_roi(self.view, ground, spec.drive, hidden)
        return sensor_reading(clean_grip, spec), clean_grip, coverage

    def _draw_sky(self, drive: Drive) -> np.ndarray:
        rng = np.random.default_rng([drive.index, 7, zlib.crc32(drive.group.encode())])
        return sky_image(
            self.view.width, self.view.height, self.view.horizon_rows, PALETTES[drive.lighting], drive.exposure, rng
        )


def sensor_reading(clean_grip: float, spec: FrameSpec) -> float:
    """What the optical sensor reports: two decimals, with noise and the drive's offset, within its range."""
    return float(np.clip(round(clean_grip + spec.drive.sensor_bias + spec.label_noise, 2), *GRIP_RANGE))


def _to_bgr8(planes_rgb, exposure: float) -> np.ndarray:
    red, green, blue = planes_rgb
    return cv2.convertScaleAbs(cv2.merge([blue, green, red]), alpha=255.0 * exposure)  # saturates to 0 ... 255


def _far_layer(view: CameraView, ground: GroundLayers, drive: Drive, palette) -> np.ndarray:
    """Road and roadside beyond the detailed texture: each column's colour at the
    texture's far edge (the roadside's beyond it) fading into the haze."""
    near_y = view.grid.y[0][::-1]
    far_y = view.far_grid.y[0]
    clear = np.exp(-view.far_distance / np.float32(drive.fog_visibility_m))
    haze = haze_colour(palette)
    planes = []
    for channel in range(3):
        profile = np.interp(far_y, near_y, ground.far_profile[::-1, channel]).astype(np.float32)[None, :]
        planes.append((profile - haze[channel]) * clear + haze[channel])
    return planes


def _read_tracks(view: CameraView, ground: GroundLayers) -> dict[str, float] | None:
    """Clean grip under each wheel track's strip of the camera file (None without tracks):
    the BEV columns the strip covers, weighted as the per-track model pools them, all rows."""
    tracks = view.calibration.wheel_tracks
    if tracks is None:
        return None
    map_x, map_y = view.bev_texture_map
    bev_grip = cv2.remap(ground.grip, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    width = view.bev_size[0]
    column_grip = bev_grip.mean(axis=0, dtype=np.float64)
    return {
        name: float(np.dot(column_weights(span, width, width), column_grip))
        for name, span in track_columns(view.calibration, tracks).items()
    }


def _read_roi(view: CameraView, ground: GroundLayers, drive: Drive, hidden: np.ndarray):
    """Clean grip and state coverage of the wheel tracks seen in the BEV, and what hides the ROI."""
    map_x, map_y = view.bev_texture_map

    def sample(layer: np.ndarray) -> np.ndarray:
        return cv2.remap(layer, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    tracks = wheel_track_weight(view.bev_ground_y - np.float32(drive.lane_offset_m))
    if tracks.sum() < 1.0:  # an ROI away from the lane: the whole ROI stands in
        tracks = np.ones_like(tracks)
    total = float(tracks.sum())
    clean_grip = float((sample(ground.grip) * tracks).sum() / total)
    coverage = {state: float((sample(weight) * tracks).sum() / total) for state, weight in ground.coverage.items()}
    bev_hidden = (
        cv2.warpPerspective(hidden, view.calibration.bev_from_image, view.bev_size, flags=cv2.INTER_NEAREST).astype(
            np.float32
        )
        / 255.0
    )
    roi = {
        "occlusion": float(bev_hidden.mean()),
        "track_occlusion": float((bev_hidden * tracks).sum() / total),
        "shadow": float(sample(ground.shadow).mean()),
    }
    return clean_grip, coverage, roi
