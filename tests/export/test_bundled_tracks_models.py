"""The bundled per-track model on the deployment side alone (onnxruntime, no torch or onnx).

`make test-minimums` runs this file too, so the oldest onnxruntime the project declares opens it
with the same outputs: the twelve outputs, the tracks' metadata, and the known answers of every one
of them (the self-test at load) on that release. (No int8 tracks model is bundled: the int8 gate
refuses it, benchmarks/README.md.)"""

from __future__ import annotations

import json
from pathlib import Path

from siwnet.model_contract import OUTPUT_NAMES, TRACK_NAMES, TRACK_OUTPUT_NAMES
from siwnet.models import DEFAULT_MODEL, TRACKS_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.known_answers import KNOWN_ANSWERS_KEY

REPO = Path(__file__).resolve().parents[2]
CAMERA = REPO / "examples" / "camera.yaml"
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))


def test_bundled_tracks_model_opens_with_every_output_and_passes_its_self_test():
    estimator = FrictionEstimator(TRACKS_MODEL, CAMERA)  # the self-test at load: every output's known answers here
    assert [o.name for o in estimator.session.get_outputs()] == [*OUTPUT_NAMES, *TRACK_OUTPUT_NAMES]
    metadata = estimator.session.get_modelmeta().custom_metadata_map
    assert set(json.loads(metadata[KNOWN_ANSWERS_KEY])["outputs"]) == {*OUTPUT_NAMES, *TRACK_OUTPUT_NAMES}
    assert estimator.tracks is not None and estimator.tracks.names == TRACK_NAMES
    for path in FRAMES:
        estimate = estimator.estimate_file(path)
        assert estimate.problem is None and estimate.tracks is not None, path.name
        for track in estimate.tracks.values():
            assert 0.0 <= track.lower <= track.friction <= track.upper <= 1.0
    # Its whole-ROI outputs are the bundled fp32 model's, bit for bit, on this release too.
    plain = FrictionEstimator(DEFAULT_MODEL, CAMERA)
    for path in FRAMES:
        a, b = estimator.estimate_file(path), plain.estimate_file(path)
        assert (a.friction, a.sigma, a.lower, a.upper) == (b.friction, b.sigma, b.lower, b.upper), path.name
