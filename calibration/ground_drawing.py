"""Draw a known road texture into a camera frame through a calibration's geometry.

The inverse of the warp, used to check it (warp the frame back and compare with the
texture), to measure anti-aliasing, and to make preview pictures without camera data.
Each frame pixel is traced back: raw frame pixel -> undistorted image pixel (lens) ->
road point (ground_from_image) -> texel. Sub-samples per pixel, box-averaged, stand in
for the sensor integrating light over its pixel area.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from siwnet.calibration import geometry, lens

SKY_BGR = (235, 215, 200)


@dataclass(eq=False)
class GroundTexture:
    """A road patch seen from above: row 0 is the far end (x_far), column 0 the left side
    (y_left); one texel is metres_per_texel square."""

    image: np.ndarray  # rows x cols x 3 uint8, BGR
    x_far: float
    y_left: float
    metres_per_texel: float

    @property
    def texel_from_ground(self) -> np.ndarray:
        """Road (x forward, y left, metres) -> texel (column, row), pixel centres at integers."""
        m = self.metres_per_texel
        return np.array([[0.0, -1 / m, self.y_left / m - 0.5], [-1 / m, 0.0, self.x_far / m - 0.5], [0.0, 0.0, 1.0]])


def draw_ground_frame(
    image_size: tuple[int, int],
    image_from_ground: np.ndarray,
    texture: GroundTexture,
    camera_matrix: np.ndarray | None = None,
    distortion_coefficients: np.ndarray | None = None,
    supersample: int = 2,
    rows_per_chunk: int = 64,
) -> np.ndarray:
    """A raw BGR frame (height x width x 3 uint8) of the textured flat road; sky above the
    horizon and outside the texture."""
    width, height = image_size
    distorted = lens.has_distortion(distortion_coefficients)
    if distorted and camera_matrix is None:
        raise ValueError("distortion coefficients need the camera matrix")
    texel_from_image = texture.texel_from_ground @ np.linalg.inv(image_from_ground)
    ground_from_image = np.linalg.inv(image_from_ground)
    sky = np.array(SKY_BGR, np.uint8)
    frame = np.empty((height, width, 3), np.uint8)
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    for top in range(0, height, rows_per_chunk):
        rows = np.arange(top, min(height, top + rows_per_chunk))
        sub_x = (np.arange(width)[:, None] + offsets[None, :]).ravel()
        sub_y = (rows[:, None] + offsets[None, :]).ravel()
        grid_x, grid_y = np.meshgrid(sub_x, sub_y)
        frame_points = np.stack([grid_x.ravel(), grid_y.ravel()], axis=1)
        image_points = (
            lens.image_from_frame_points(camera_matrix, distortion_coefficients, frame_points)
            if distorted and camera_matrix is not None
            else frame_points
        )
        # Behind the camera or above the horizon the ray never meets the road.
        on_road = geometry.homogeneous_scale(ground_from_image, image_points) > 0
        texel = geometry.apply_homography(texel_from_image, image_points)
        texel[~on_road] = -1e6
        map_x = texel[:, 0].reshape(grid_x.shape).astype(np.float32)
        map_y = texel[:, 1].reshape(grid_x.shape).astype(np.float32)
        samples = cv2.remap(
            texture.image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=SKY_BGR
        )
        outside = (map_x < -0.5) | (map_y < -0.5)
        samples[outside] = sky
        frame[rows] = cv2.resize(samples, (width, len(rows)), interpolation=cv2.INTER_AREA)
    return frame


def road_texture(
    seed: int = 0,
    x_near: float = 4.0,
    x_far: float = 20.0,
    half_width_m: float = 5.0,
    metres_per_texel: float = 0.01,
    grain: float = 1.0,
) -> GroundTexture:
    """A winter road patch: grey asphalt grain (texel-sized, `grain` scales its contrast),
    larger smooth blotches, packed-snow patches, dashed centre and solid edge markings."""
    rng = np.random.default_rng(seed)
    rows = int(round((x_far - x_near) / metres_per_texel))
    cols = int(round(2 * half_width_m / metres_per_texel))
    blotches = _smooth_field(rng, rows, cols, metres_per_texel, 0.25)
    snow_field = _smooth_field(rng, rows, cols, metres_per_texel, 0.6)
    grey = 95 + 14 * blotches + grain * 22 * rng.standard_normal((rows, cols)).astype(np.float32)
    snow = np.clip((snow_field - 0.6) * 3.0, 0.0, 1.0)
    # Lateral position of each column (metres, + left) and distance of each row.
    y = half_width_m - (np.arange(cols) + 0.5) * metres_per_texel
    x = x_far - (np.arange(rows) + 0.5) * metres_per_texel
    marking = np.zeros((rows, cols), np.float32)
    marking[:, np.abs(y - 1.85) < 0.06] = 1.0  # left lane edge (solid)
    marking[:, np.abs(y + 1.85) < 0.06] = 1.0  # right lane edge (solid)
    dashed = (np.mod(x, 12.0) < 3.0)[:, None] & (np.abs(y) < 0.06)[None, :]
    marking[dashed] = 1.0
    bright = np.maximum(snow, 0.85 * marking)
    value = grey * (1 - bright) + (225 + 8 * blotches) * bright
    image = np.clip(np.stack([value * 1.04, value * 1.0, value * 0.97], axis=2), 0, 255).astype(np.uint8)
    return GroundTexture(image=image, x_far=x_far, y_left=half_width_m, metres_per_texel=metres_per_texel)


def _smooth_field(
    rng: np.random.Generator, rows: int, cols: int, metres_per_texel: float, scale_m: float
) -> np.ndarray:
    """Unit-variance Gaussian noise smoothed over about scale_m: made on a grid of
    scale_m/4 cells and upsampled, which is much faster than a wide blur at full size."""
    cell = scale_m / 4
    coarse_rows = max(2, int(np.ceil(rows * metres_per_texel / cell)) + 1)
    coarse_cols = max(2, int(np.ceil(cols * metres_per_texel / cell)) + 1)
    coarse = cv2.GaussianBlur(rng.standard_normal((coarse_rows, coarse_cols)).astype(np.float32), (0, 0), 4.0)
    field = cv2.resize(coarse, (cols, rows), interpolation=cv2.INTER_CUBIC)
    standardised: np.ndarray = (field - field.mean()) / (field.std() + 1e-9)
    return standardised
