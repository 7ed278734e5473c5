"""The known-answer self-test of the per-track models: answers for the track outputs, checked at load.

A model whose track outputs were changed (even with its graph hash recomputed), or whose answers
no longer cover its tracks, is refused when it opens; deploy/stamp_self_test.py gives a tracks
model without a self-test answers for every output."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

onnx = pytest.importorskip("onnx")

from siwnet.model_contract import OUTPUT_NAMES, TRACK_OUTPUT_NAMES  # noqa: E402
from siwnet.models import TRACKS_MODEL  # noqa: E402
from siwnet.runtime.estimator import FrictionEstimator  # noqa: E402
from siwnet.runtime.known_answers import GRAPH_SHA256_KEY, KNOWN_ANSWERS_KEY, SelfTestError, graph_sha256  # noqa: E402

TRACK_MODELS = [TRACKS_MODEL]


def metadata(model: onnx.ModelProto) -> dict[str, str]:
    return {p.key: p.value for p in model.metadata_props}


def with_metadata(model: onnx.ModelProto, values: dict[str, str]) -> None:
    del model.metadata_props[:]
    for key, value in values.items():
        model.metadata_props.add(key=key, value=value)


def rehashed(model: onnx.ModelProto) -> None:
    """The graph hash recomputed for the changed graph, as a careless re-save or a deliberate edit would."""
    with_metadata(model, metadata(model) | {GRAPH_SHA256_KEY: graph_sha256(model.SerializeToString())})


@pytest.fixture(params=TRACK_MODELS, ids=lambda path: path.stem)
def tracks_model(request):
    return request.param


def test_the_stamped_answers_cover_every_track_output(tracks_model, repo_root):
    answers = json.loads(metadata(onnx.load(str(tracks_model)))[KNOWN_ANSWERS_KEY])
    assert set(answers["outputs"]) == {*OUTPUT_NAMES, *TRACK_OUTPUT_NAMES}
    estimator = FrictionEstimator(tracks_model, repo_root / "examples" / "camera.yaml")  # passes them here
    assert estimator.tracks is not None


def test_swapped_track_outputs_fail_at_load(tracks_model, tmp_path, repo_root):
    """The left and right tracks' outputs swapped in the graph, the hash made to match: the answers catch it."""
    model = onnx.load(str(tracks_model))
    swap = {f"{name}_left": f"{name}_right" for name in ("friction", "sigma", "lower", "upper")}
    swap |= {right: left for left, right in swap.items()}
    for node in model.graph.node:
        node.output[:] = [swap.get(name, name) for name in node.output]
        node.input[:] = [swap.get(name, name) for name in node.input]
    rehashed(model)
    path = tmp_path / "swapped.onnx"
    onnx.save(model, str(path))
    with pytest.raises(SelfTestError, match=r"fails its known-answer self-test .*(friction|lower|upper)_(left|right)"):
        FrictionEstimator(path, repo_root / "examples" / "camera.yaml")


def test_answers_stripped_of_the_tracks_fail_at_load(tracks_model, tmp_path, repo_root):
    model = onnx.load(str(tracks_model))
    answers = json.loads(metadata(model)[KNOWN_ANSWERS_KEY])
    answers["outputs"] = {name: answers["outputs"][name] for name in OUTPUT_NAMES}
    with_metadata(model, metadata(model) | {KNOWN_ANSWERS_KEY: json.dumps(answers)})
    path = tmp_path / "stripped.onnx"
    onnx.save(model, str(path))
    with pytest.raises(SelfTestError, match="known answers do not cover its output.* friction_left"):
        FrictionEstimator(path, repo_root / "examples" / "camera.yaml")


@pytest.mark.slow
def test_stamp_self_test_script_answers_the_track_outputs(tmp_path, repo_root):
    pytest.importorskip("torch")
    model = onnx.load(str(TRACKS_MODEL))
    with_metadata(model, {k: v for k, v in metadata(model).items() if k not in (KNOWN_ANSWERS_KEY, GRAPH_SHA256_KEY)})
    bare = tmp_path / "bare.onnx"
    onnx.save(model, str(bare))
    with pytest.raises(SelfTestError, match="no self-test"):
        FrictionEstimator(bare, repo_root / "examples" / "camera.yaml")
    done = subprocess.run(
        [sys.executable, str(repo_root / "deploy" / "stamp_self_test.py"), str(bare)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    answers = json.loads(metadata(onnx.load(str(bare)))[KNOWN_ANSWERS_KEY])
    assert set(answers["outputs"]) == {*OUTPUT_NAMES, *TRACK_OUTPUT_NAMES}
    assert FrictionEstimator(bare, repo_root / "examples" / "camera.yaml").tracks is not None
