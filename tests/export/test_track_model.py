"""The per-track model: its whole-ROI outputs are the fp32 model's bit for bit, its track
outputs PyTorch's, its metadata names the tracks, and its self-test covers the new outputs."""

from __future__ import annotations

import json

import numpy as np
import onnx
import pytest
from onnx import numpy_helper

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.calibration.wheel_tracks import track_columns
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.model_contract import INPUT_NAME, OUTPUT_NAMES, TRACK_OUTPUT_NAMES, ModelContractError
from siwnet.models import DEFAULT_MODEL
from siwnet.runtime.frames import decode_frame, read_frame_bytes
from siwnet.runtime.known_answers import KNOWN_ANSWERS_KEY, SelfTestError, check_model
from siwnet.runtime.session import SessionSettings, open_session
from siwnet.runtime.track_outputs import read_tracks

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def example_bevs(repo_root):
    warp = BevWarp(load_calibration(DEFAULT_CAMERA))
    frames = sorted((repo_root / "examples" / "frames").glob("*.jpg"))
    return np.stack([warp.warp(decode_frame(read_frame_bytes(path))) for path in frames])


def run(path_or_bytes, names, bevs):
    session = open_session(path_or_bytes, SessionSettings(intra_op_threads=2))
    return dict(zip(names, session.run(list(names), {INPUT_NAME: bevs})))


def test_whole_roi_outputs_are_the_fp32_models_bit_for_bit(tracks_model, example_bevs):
    path, _, differences = tracks_model
    before = run(DEFAULT_MODEL, OUTPUT_NAMES, example_bevs)
    after = run(path, OUTPUT_NAMES + TRACK_OUTPUT_NAMES, example_bevs)
    for name in OUTPUT_NAMES:
        assert np.array_equal(before[name], after[name]), name
    # The export compared onnxruntime with PyTorch on its parity images.
    assert set(differences) == set(TRACK_OUTPUT_NAMES) and max(differences.values()) <= 2e-5
    for track in ("left", "right"):
        friction, lower, upper = (after[f"{n}_{track}"] for n in ("friction", "lower", "upper"))
        assert np.all((lower >= 0) & (lower <= friction) & (friction <= upper) & (upper <= 1))


def test_metadata_names_the_tracks_and_their_columns(tracks_model):
    path, _, _ = tracks_model
    tracks = read_tracks(open_session(path, SessionSettings(intra_op_threads=1)), str(path))
    calibration = load_calibration(DEFAULT_CAMERA)
    expected = track_columns(calibration, calibration.wheel_tracks)
    assert tracks.names == ("left", "right") and tracks.sigma_scale == pytest.approx(1.3)
    for name in tracks.names:
        assert tracks.bev_columns[name] == pytest.approx(expected[name], abs=1e-4)
    # A whole-ROI model has none.
    assert read_tracks(open_session(DEFAULT_MODEL, SessionSettings(intra_op_threads=1))) is None


def test_self_test_covers_the_track_outputs(tracks_model):
    path, _, _ = tracks_model
    data = path.read_bytes()
    session = open_session(data, SessionSettings(intra_op_threads=2))
    metadata = session.get_modelmeta().custom_metadata_map
    answers = json.loads(metadata[KNOWN_ANSWERS_KEY])
    assert set(answers["outputs"]) == set(OUTPUT_NAMES + TRACK_OUTPUT_NAMES)
    assert check_model(session, data, metadata, False, "m", "here") <= 1.0
    # A known answer of a track that the model does not give is found out.
    answers["outputs"]["friction_right"][0] += 0.01
    changed = {**metadata, KNOWN_ANSWERS_KEY: json.dumps(answers)}
    with pytest.raises(SelfTestError, match="friction_right of known answer 1"):
        check_model(session, data, changed, False, "m", "here")


def test_a_changed_track_head_weight_is_refused_at_load(tracks_model, tmp_path):
    path, _, _ = tracks_model
    proto = onnx.load(str(path))
    weight = next(t for t in proto.graph.initializer if t.name.startswith("tracks/") and len(t.dims) == 2)
    values = numpy_helper.to_array(weight).copy()
    values.flat[0] += 0.5
    weight.CopyFrom(numpy_helper.from_array(values, weight.name))
    changed = tmp_path / "changed.onnx"
    onnx.save(proto, str(changed))
    data = changed.read_bytes()
    session = open_session(data, SessionSettings(intra_op_threads=1))
    with pytest.raises(SelfTestError, match="SHA-256 differs"):
        check_model(session, data, session.get_modelmeta().custom_metadata_map, False, "m", "here")


def test_track_outputs_without_track_metadata_are_refused(tracks_model, tmp_path):
    path, _, _ = tracks_model
    proto = onnx.load(str(path))
    kept = [p for p in proto.metadata_props if p.key != "siwnet.tracks"]
    del proto.metadata_props[:]
    proto.metadata_props.extend(kept)
    bare = tmp_path / "bare.onnx"
    onnx.save(proto, str(bare))
    with pytest.raises(ModelContractError, match="friction_left.* but no siwnet.tracks metadata"):
        read_tracks(open_session(bare, SessionSettings(intra_op_threads=1)), "bare.onnx")


def test_a_point_head_with_a_hidden_layer_exports_as_pytorch_computes_it(tmp_path, example_bevs):
    """The bundled tracks model's kind of head: standardisation, 512 -> 64 -> 1 with a ReLU, sigmoid."""
    import torch

    from siwnet.calibration.wheel_tracks import column_weights
    from siwnet.export.from_onnx import checkpoint_from_onnx
    from siwnet.export.track_model import export_tracks_model
    from siwnet.training.track_head import TrackHeads

    calibration = load_calibration(DEFAULT_CAMERA)
    spans = track_columns(calibration, calibration.wheel_tracks)
    weights = np.array([column_weights(spans[name], 324, 11) for name in ("left", "right")])
    torch.manual_seed(0)
    heads = TrackHeads.from_model(checkpoint_from_onnx(DEFAULT_MODEL).model(), weights, hidden=64)
    heads.point[0].mean.fill_(0.3)
    heads.point[0].std.fill_(0.5)
    path = tmp_path / "hidden.onnx"
    differences = export_tracks_model(DEFAULT_MODEL, heads, spans, "test: a hidden point head", path, example_bevs)
    assert max(differences.values()) <= 2e-5
    after = run(str(path), TRACK_OUTPUT_NAMES, example_bevs)
    assert np.ptp(after["friction_left"]) > 0.01  # the head's output moves with the frame: not a constant
    data = path.read_bytes()
    session = open_session(data, SessionSettings(intra_op_threads=2))
    assert check_model(session, data, session.get_modelmeta().custom_metadata_map, False, "m", "here") <= 1.0
