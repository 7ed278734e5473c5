"""How densely the bird's-eye-view warp samples the raw frame, measured on a Calibration.

Kept apart from the file handling: the warp (supersampling), the runtime (JPEG decode
reduction) and `siwnet calibrate` (its report) all ask these questions of a calibration.
"""

from __future__ import annotations

import numpy as np

from siwnet.calibration.calibration import Calibration


def sampling_at_edges(calibration: Calibration) -> tuple[float, float]:
    """Raw frame pixels per BEV pixel along the ROI's near (bottom) and far (top) edges.

    Above 1 the warp shrinks the frame there (aliasing risk); below 1 it magnifies it
    (the far edge of a long ROI: detail there is limited by the camera, not the BEV).
    """
    width, height = calibration.bev_size
    columns = np.arange(width, dtype=np.float64)

    def edge_length(row: float) -> float:
        frame_points = calibration.frame_from_bev_points(np.stack([columns, np.full(width, row)], axis=1))
        return float(np.linalg.norm(np.diff(frame_points, axis=0), axis=1).sum())

    return edge_length(height - 1) / (width - 1), edge_length(0) / (width - 1)


def sampling_across_edges(calibration: Calibration) -> tuple[float, float]:
    """Raw frame pixels per BEV pixel in the BEV's vertical direction at the near and far
    edges (the perspective squeezes depth far more than width)."""
    width, height = calibration.bev_size
    columns = np.arange(width, dtype=np.float64)

    def row_step(row: float, next_row: float) -> float:
        here = calibration.frame_from_bev_points(np.stack([columns, np.full(width, row)], axis=1))
        there = calibration.frame_from_bev_points(np.stack([columns, np.full(width, next_row)], axis=1))
        return float(np.linalg.norm(there - here, axis=1).mean() / abs(next_row - row))

    return row_step(height - 1, height - 2), row_step(0, 1)


def roi_area_px(calibration: Calibration) -> float:
    """Area of the ROI quadrilateral in undistorted image pixels (shoelace formula)."""
    x, y = calibration.roi_image_points[:, 0], calibration.roi_image_points[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
