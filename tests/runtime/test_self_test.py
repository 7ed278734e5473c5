"""The self-test at load: every model the runtime opens has its graph hash and known answers
checked first, and a model that was altered, or whose answers do not hold here, is refused
in one line, exit 2, by every command."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from siwnet.commands import evaluate, fleet, infer, profile, stream
from siwnet.models import DEFAULT_INT8_MODEL, DEFAULT_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.known_answers import (
    GRAPH_SHA256_KEY,
    KNOWN_ANSWERS_KEY,
    SelfTestError,
    graph_sha256,
    known_inputs,
    texture_specs,
)

onnx = pytest.importorskip("onnx")


def test_the_textures_are_the_same_pixels_on_every_machine():
    """The stored answers hold only if every CPU and numpy version makes these exact pixels."""
    digests = {
        quantised: hashlib.sha256(known_inputs(texture_specs(None, quantised), (324, 324, 3)).tobytes()).hexdigest()
        for quantised in (False, True)
    }
    assert digests == {
        False: "6e81d9b65c8629c9898181b69ae5754f63cb89580d360fec2cadd4def5797e98",
        True: "fd057189fa486c4496c744a101ddc3fb4f119212f1e3d92f708ed043d1c79c2e",
    }


def test_textures_match_the_brightness_and_contrast_they_are_given():
    bevs = np.random.default_rng(0).normal((90, 110, 130), (20, 30, 40), (2, 64, 64, 3)).clip(0, 255)
    matched = texture_specs(bevs, quantised=False)
    assert len(matched) == 1 and len(texture_specs(bevs)) == 3
    pixels = known_inputs(matched, (324, 324, 3)).reshape(-1, 3).astype(np.float64)
    np.testing.assert_allclose(pixels.mean(axis=0), (90, 110, 130), atol=3)
    np.testing.assert_allclose(pixels.std(axis=0), (20, 30, 40), rtol=0.1)


@pytest.mark.parametrize("path, answers", [(DEFAULT_MODEL, 1), (DEFAULT_INT8_MODEL, 3)])
def test_the_bundled_models_carry_their_self_test_and_pass_it_here(path, answers, repo_root):
    metadata = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
    assert len(json.loads(metadata[KNOWN_ANSWERS_KEY])["textures"]) == answers
    assert metadata[GRAPH_SHA256_KEY] == graph_sha256(path.read_bytes())
    estimator = FrictionEstimator(path, repo_root / "examples" / "camera.yaml")
    assert 0.0 <= estimator.estimate_file(repo_root / "examples" / "frames" / "000000.jpg").friction <= 1.0


def scaled_weights(source, path, rehash: bool):
    """The model with its largest float initializer multiplied by 1.5, metadata kept; with
    rehash the graph's hash is recorded again, so only the known answers can tell."""
    model = onnx.load(str(source))
    largest = max(
        (i for i in model.graph.initializer if i.data_type == onnx.TensorProto.FLOAT),
        key=lambda i: int(np.prod(i.dims)),
    )
    largest.CopyFrom(onnx.numpy_helper.from_array(onnx.numpy_helper.to_array(largest) * 1.5, largest.name))
    if rehash:
        for prop in model.metadata_props:
            if prop.key == GRAPH_SHA256_KEY:
                prop.value = graph_sha256(model.SerializeToString())
    onnx.save(model, str(path))
    return path


def only_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture(scope="module")
def altered(tmp_path_factory):
    folder = tmp_path_factory.mktemp("altered")
    return {
        "hash": scaled_weights(DEFAULT_MODEL, folder / "weights.onnx", rehash=False),
        "answers": scaled_weights(DEFAULT_MODEL, folder / "rehashed.onnx", rehash=True),
        "int8 answers": scaled_weights(DEFAULT_INT8_MODEL, folder / "int8.onnx", rehash=True),
    }


EXPECTED = {
    "hash": "the graph's SHA-256 differs from the one its export recorded",
    "answers": "fails its known-answer self-test on this CPU",
    "int8 answers": "fails its known-answer self-test on this CPU",
}


@pytest.mark.parametrize("case", sorted(EXPECTED))
def test_siwnet_infer_refuses_an_altered_model_in_one_line(case, altered, repo_root, tmp_path, capsys):
    out = tmp_path / "rows.csv"
    assert infer.main([str(repo_root / "examples" / "frames"), "--model", str(altered[case]), "-o", str(out)]) == 2
    line = only_line(capsys)
    assert EXPECTED[case] in line and str(altered[case]) in line, line
    if case != "hash":
        assert "difference" in line and "limit" in line, line  # which output drifted, by how much
    assert not out.exists()
    # For experiments the check can be skipped: the model then runs, with its altered numbers.
    assert (
        infer.main(
            [
                str(repo_root / "examples" / "frames"),
                "--model",
                str(altered[case]),
                "-o",
                str(out),
                "-q",
                "--skip-self-test",
            ]
        )
        == 0
    )


@pytest.mark.slow
def test_every_command_runs_the_self_test(altered, repo_root, tmp_path, capsys):
    model, frames = str(altered["answers"]), str(repo_root / "examples" / "frames")
    labels = tmp_path / "labels.csv"
    labels.write_text("image,friction\n" + f"{frames}/000000.jpg,0.5\n")
    commands = {
        "stream": lambda: stream.main([frames, "--model", model, "--every-frame", "-o", str(tmp_path / "s.jsonl")]),
        "eval": lambda: evaluate.main(
            ["--model", model, "--data", str(labels), "--calib", str(repo_root / "examples" / "camera.yaml")]
        ),
        "fleet": lambda: fleet.main([frames, "--model", model, "-o", str(tmp_path / "f.csv")]),
        "profile": lambda: profile.main(["--model", model, "--runs", "1", "--warmup", "0", "--cores", "1"]),
    }
    for name, run in commands.items():
        if name == "fleet":
            pytest.importorskip("ray")
        assert run() == 2, name
        assert EXPECTED["answers"] in capsys.readouterr().err, name


def test_a_model_without_a_self_test_is_refused_with_the_way_out(repo_root, tmp_path):
    model = onnx.load(str(DEFAULT_MODEL))
    kept = [p for p in model.metadata_props if p.key not in (KNOWN_ANSWERS_KEY, GRAPH_SHA256_KEY)]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    onnx.save(model, str(tmp_path / "bare.onnx"))
    with pytest.raises(SelfTestError, match=r"no self-test in the model \(siwnet.graph_sha256 missing\): re-export"):
        FrictionEstimator(tmp_path / "bare.onnx", None)
    assert FrictionEstimator(tmp_path / "bare.onnx", None, self_test=False).contract.quantization == "none"


@pytest.mark.parametrize(
    "answers, message",
    [
        ("{", "is unreadable"),
        ('{"generator": 99}', "known answers of generator 99"),
        (
            json.dumps(
                {
                    "generator": 1,
                    "textures": [{"seed": 1, "mean": [1, 2, 3], "spread": [1, 1, 1]}],
                    "outputs": {"friction": [0.5, 0.5], "sigma": [0.1], "lower": [0.4], "upper": [0.6]},
                }
            ),
            "malformed",
        ),
        (
            json.dumps(
                {
                    "generator": 1,
                    "textures": [{"seed": 1, "mean": [1, 2, 3], "spread": [1, 1, 1]}],
                    "outputs": {"friction": [float("nan")], "sigma": [0.1], "lower": [0.4], "upper": [0.6]},
                }
            ),
            "malformed",
        ),
    ],
)
def test_hostile_known_answers_are_refused_in_one_line(answers, message, tmp_path):
    model = onnx.load(str(DEFAULT_MODEL))
    for prop in model.metadata_props:
        if prop.key == KNOWN_ANSWERS_KEY:
            prop.value = answers
    onnx.save(model, str(tmp_path / "m.onnx"))
    with pytest.raises(SelfTestError, match=message) as error:
        FrictionEstimator(tmp_path / "m.onnx", None)
    assert "\n" not in str(error.value)


def test_a_file_that_is_no_protobuf_is_refused():
    with pytest.raises(SelfTestError, match="not an ONNX model file"):
        graph_sha256(b"\x0f" * 10)
    with pytest.raises(SelfTestError, match="no graph"):
        graph_sha256(b"\x08\x08")  # ir_version 8 and nothing else
