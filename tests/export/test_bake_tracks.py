"""siwnet bake of a per-track model: the track outputs and metadata kept, the tracks as the two-step pipeline's.

fp32: the bundled tracks model; int8: the int8 model the export's recipe makes of a tracks model
(tests/export/conftest.py; the bundled tracks model's own is refused by the int8 gate)."""

from pathlib import Path

import pytest

onnx = pytest.importorskip("onnx")

from siwnet.commands.bake import main as bake_main  # noqa: E402
from siwnet.model_contract import (  # noqa: E402
    OUTPUT_NAMES,
    TRACK_COLUMNS_KEY,
    TRACK_NAMES,
    TRACK_OUTPUT_NAMES,
    TRACK_SIGMA_SCALE_KEY,
    TRACK_TRAINED_ON_KEY,
    TRACKS_KEY,
)
from siwnet.models import TRACKS_MODEL  # noqa: E402
from siwnet.runtime.estimator import FrictionEstimator  # noqa: E402
from siwnet.runtime.known_answers import KNOWN_ANSWERS_KEY, read_answers  # noqa: E402
from siwnet.runtime.session import open_session  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
CAMERA = REPO / "examples" / "camera.yaml"  # the bundled camera, with the wheel tracks the models were built for
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))
TRACK_KEYS = (TRACKS_KEY, TRACK_COLUMNS_KEY, TRACK_SIGMA_SCALE_KEY, TRACK_TRAINED_ON_KEY)


@pytest.mark.parametrize("kind", ["fp32", "int8"])
@pytest.mark.slow
def test_baked_tracks_model_keeps_its_tracks_and_equals_the_two_step_pipeline(tmp_path, kind, request):
    model = TRACKS_MODEL if kind == "fp32" else request.getfixturevalue("tracks_int8_model")[0]
    out = tmp_path / "baked.onnx"
    assert bake_main([str(model), "--calib", str(CAMERA), "-o", str(out)]) == 0
    session = open_session(out)
    assert [o.name for o in session.get_outputs()] == [*OUTPUT_NAMES, *TRACK_OUTPUT_NAMES]
    baked_metadata = session.get_modelmeta().custom_metadata_map
    plain_metadata = open_session(model).get_modelmeta().custom_metadata_map
    assert {k: baked_metadata[k] for k in TRACK_KEYS} == {k: plain_metadata[k] for k in TRACK_KEYS}
    _, answers = read_answers(baked_metadata[KNOWN_ANSWERS_KEY], "baked")
    assert set(answers) == {*OUTPUT_NAMES, *TRACK_OUTPUT_NAMES}  # its self-test covers the tracks too

    baked = FrictionEstimator(out, None)  # passes that self-test here
    plain = FrictionEstimator(model, CAMERA, decode="full")
    assert baked.baked is not None and baked.tracks is not None and plain.tracks is not None
    for path in FRAMES:
        a, b = plain.estimate_file(path), baked.estimate_file(path)
        assert a.tracks is not None and b.tracks is not None and set(b.tracks) == set(TRACK_NAMES)
        for track in TRACK_NAMES:
            for name in ("friction", "sigma", "lower", "upper", "grip"):
                assert abs(getattr(a.tracks[track], name) - getattr(b.tracks[track], name)) <= 1e-6, (path, track)
        assert abs(a.friction - b.friction) <= 1e-6
