"""The per-track part of the model contract: a model's wheel tracks, read and checked.

The keys and output names live in model_contract.py with the rest of the contract; this
module reads them from an onnxruntime session, as the runtime does for every model.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from siwnet.model_contract import (
    TRACK_COLUMNS_KEY,
    TRACK_NAMES,
    TRACK_OUTPUT_NAMES,
    TRACK_SIGMA_SCALE_KEY,
    TRACKS_KEY,
    ModelContractError,
    _number,
    _numbers,
    _shown,
)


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
            raise ModelContractError(f"{model_name}: outputs {', '.join(present)} but no {TRACKS_KEY} metadata; "
                                     "build the tracks model with `make demo-tracks`")
        return None
    names = tuple(metadata[TRACKS_KEY].split(","))
    if names != TRACK_NAMES:
        raise ModelContractError(f"{model_name}: metadata {TRACKS_KEY}={_shown(metadata[TRACKS_KEY])}; this runtime "
                                 f"knows the tracks {','.join(TRACK_NAMES)}")
    for name in TRACK_OUTPUT_NAMES:
        if name not in outputs or outputs[name].type != "tensor(float)" or len(outputs[name].shape) != 1:
            raise ModelContractError(f"{model_name}: names its tracks but output {name!r} is missing or not float32 "
                                     "of shape [N]; rebuild the tracks model")
    if TRACK_COLUMNS_KEY not in metadata:
        raise ModelContractError(f"{model_name}: names its tracks but has no {TRACK_COLUMNS_KEY} metadata")
    spans = metadata[TRACK_COLUMNS_KEY].split(";")
    columns = {}
    for name, text in zip(TRACK_NAMES, spans):
        values = _numbers({TRACK_COLUMNS_KEY: text}, TRACK_COLUMNS_KEY, 2, model_name)
        if not 0 <= values[0] < values[1]:
            raise ModelContractError(f"{model_name}: metadata {TRACK_COLUMNS_KEY}: the {name} span {text!r} is not "
                                     "first,last with 0 <= first < last")
        columns[name] = (values[0], values[1])
    if len(spans) != len(TRACK_NAMES):
        raise ModelContractError(f"{model_name}: metadata {TRACK_COLUMNS_KEY} should hold {len(TRACK_NAMES)} spans")
    scale = _number(metadata, TRACK_SIGMA_SCALE_KEY, float, model_name) if TRACK_SIGMA_SCALE_KEY in metadata else 1.0
    if not scale > 0.0:
        raise ModelContractError(f"{model_name}: metadata {TRACK_SIGMA_SCALE_KEY}={scale:g} is not positive")
    return ModelTracks(names, columns, scale)
