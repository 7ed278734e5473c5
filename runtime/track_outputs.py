"""Per-wheel-track outputs: whether a run has them, and reading them off a model run.

A run reports per-track friction only when both the model (its track outputs and metadata,
siwnet.track_contract) and the camera file (`wheel_tracks`) have tracks, and they are the
same strips: a model pools fixed BEV columns, so a camera whose strips lie elsewhere would
get numbers for road that is not under its wheels. That is refused when the estimator opens,
in one line. Either side without tracks gives the whole-ROI results alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from siwnet.calibration.calibration import Calibration, CalibrationError
from siwnet.calibration.wheel_tracks import track_columns
from siwnet.model_contract import TRACK_NAMES, ModelContract, ModelOutputError, track_output_names
from siwnet.runtime.estimate import Estimates
from siwnet.track_contract import ModelTracks, read_tracks

# A camera's strip may lie this many BEV pixels off the model's (0.025 m on the bundled camera).
COLUMN_TOLERANCE_PX = 2.0


def run_tracks(session: Any, calibration: Calibration | None, model_name: str) -> ModelTracks | None:
    """The model's tracks when this run reports them (both sides have them), else None.

    CalibrationError (one line) when the camera file's strips are not the model's.
    """
    tracks = read_tracks(session, model_name)
    if tracks is None or calibration is None or calibration.wheel_tracks is None:
        return None
    camera = track_columns(calibration, calibration.wheel_tracks)
    for name in TRACK_NAMES:
        model_span, camera_span = tracks.bev_columns[name], camera[name]
        if max(abs(a - b) for a, b in zip(model_span, camera_span)) > COLUMN_TOLERANCE_PX:
            raise CalibrationError(
                f"{model_name} estimates the {name} wheel track on BEV columns {model_span[0]:.1f} to "
                f"{model_span[1]:.1f}, but the camera file's {name} strip covers {camera_span[0]:.1f} to "
                f"{camera_span[1]:.1f}: set the camera's tracks to the model's (siwnet calibrate tracks) or "
                "remove wheel_tracks for whole-ROI results only")
    return tracks


def output_names(tracks: ModelTracks | None) -> list[str]:
    """The track outputs a run asks for: none without tracks."""
    return [] if tracks is None else [name for track in TRACK_NAMES for name in track_output_names(track)]


def track_estimates(outputs: Sequence[Any], contract: ModelContract, batch: int) -> dict[str, Estimates]:
    """Estimates per track from the track outputs of a run (in output_names' order); ModelOutputError
    when one is not of shape [batch]."""
    estimates = {}
    for k, track in enumerate(TRACK_NAMES):
        values = []
        for name, output in zip(track_output_names(track), outputs[4 * k:4 * k + 4]):
            if tuple(getattr(output, "shape", ())) != (batch,):
                raise ModelOutputError(f"the model broke its contract: output {name!r} has shape "
                                       f"{list(getattr(output, 'shape', ()))} for a batch of {batch} frames (needs "
                                       f"[{batch}]); no result of this batch can be used")
            values.append(np.asarray(output, dtype=np.float32))
        friction, sigma, lower, upper = values
        estimates[track] = Estimates(friction, sigma, lower, upper, contract.grip_from_friction(friction.astype(np.float64)))
    return estimates
