"""Per-wheel-track outputs: whether a run has them, and reading them off a model run.

A run reports per-track friction only when both the model (its track outputs and metadata,
read_tracks below) and the camera file (`wheel_tracks`) have tracks, and they are the
same strips: a model pools fixed BEV columns, so a camera whose strips lie elsewhere would
get numbers for road that is not under its wheels. That is refused when the estimator opens,
in one line. Either side without tracks gives the whole-ROI results alone. The keys and
output names are the model contract's (siwnet.model_contract); read_tracks checks them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from siwnet.calibration.calibration import Calibration, CalibrationError
from siwnet.calibration.wheel_tracks import track_columns
from siwnet.model_contract import (
    TRACK_COLUMNS_KEY,
    TRACK_NAMES,
    TRACK_OUTPUT_NAMES,
    TRACK_SIGMA_SCALE_KEY,
    TRACKS_KEY,
    ModelContract,
    ModelContractError,
    ModelOutputError,
    _number,
    _numbers,
    _shown,
    track_output_names,
)
from siwnet.runtime.estimate import Estimates

# A camera's strip may lie this many BEV pixels off the model's (0.025 m on the bundled camera).
COLUMN_TOLERANCE_PX = 2.0


@dataclass(frozen=True)
class ModelTracks:
    """What a per-track model says about its tracks."""

    names: tuple[str, ...]
    bev_columns: dict[str, tuple[float, float]]
    sigma_scale: float


def read_tracks(session: Any, model_name: str = "model") -> ModelTracks | None:
    """The tracks a model estimates (checked outputs and metadata), or None for a whole-ROI model."""
    metadata = session.get_modelmeta().custom_metadata_map
    outputs = {o.name: o for o in session.get_outputs()}
    if TRACKS_KEY not in metadata:
        present = [name for name in TRACK_OUTPUT_NAMES if name in outputs]
        if present:
            raise ModelContractError(
                f"{model_name}: outputs {', '.join(present)} but no {TRACKS_KEY} metadata; "
                "build the tracks model with `make demo-tracks`"
            )
        return None
    names = tuple(metadata[TRACKS_KEY].split(","))
    if names != TRACK_NAMES:
        raise ModelContractError(
            f"{model_name}: metadata {TRACKS_KEY}={_shown(metadata[TRACKS_KEY])}; this runtime "
            f"knows the tracks {','.join(TRACK_NAMES)}"
        )
    for name in TRACK_OUTPUT_NAMES:
        if name not in outputs or outputs[name].type != "tensor(float)" or len(outputs[name].shape) != 1:
            raise ModelContractError(
                f"{model_name}: names its tracks but output {name!r} is missing or not float32 "
                "of shape [N]; rebuild the tracks model"
            )
    if TRACK_COLUMNS_KEY not in metadata:
        raise ModelContractError(f"{model_name}: names its tracks but has no {TRACK_COLUMNS_KEY} metadata")
    spans = metadata[TRACK_COLUMNS_KEY].split(";")
    columns = {}
    for name, text in zip(TRACK_NAMES, spans):
        values = _numbers({TRACK_COLUMNS_KEY: text}, TRACK_COLUMNS_KEY, 2, model_name)
        if not 0 <= values[0] < values[1]:
            raise ModelContractError(
                f"{model_name}: metadata {TRACK_COLUMNS_KEY}: the {name} span {text!r} is not "
                "first,last with 0 <= first < last"
            )
        columns[name] = (values[0], values[1])
    if len(spans) != len(TRACK_NAMES):
        raise ModelContractError(f"{model_name}: metadata {TRACK_COLUMNS_KEY} should hold {len(TRACK_NAMES)} spans")
    scale = _number(metadata, TRACK_SIGMA_SCALE_KEY, float, model_name) if TRACK_SIGMA_SCALE_KEY in metadata else 1.0
    if not scale > 0.0:
        raise ModelContractError(f"{model_name}: metadata {TRACK_SIGMA_SCALE_KEY}={scale:g} is not positive")
    return ModelTracks(names, columns, scale)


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
                "remove wheel_tracks for whole-ROI results only"
            )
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
        for name, output in zip(track_output_names(track), outputs[4 * k : 4 * k + 4]):
            if tuple(getattr(output, "shape", ())) != (batch,):
                raise ModelOutputError(
                    f"the model broke its contract: output {name!r} has shape "
                    f"{list(getattr(output, 'shape', ()))} for a batch of {batch} frames (needs "
                    f"[{batch}]); no result of this batch can be used"
                )
            values.append(np.asarray(output, dtype=np.float32))
        friction, sigma, lower, upper = values
        estimates[track] = Estimates(
            friction, sigma, lower, upper, contract.grip_from_friction(friction.astype(np.float64))
        )
    return estimates
