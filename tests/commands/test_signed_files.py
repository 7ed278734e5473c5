"""Signed models and camera files through the commands: `siwnet sign` / `siwnet verify`, and the trust
policy at load refusing, in one line with exit 2 and before any onnxruntime session opens, every file
that is not signed by a trusted key as it is (docs/signing.md)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from siwnet.commands import infer
from siwnet.commands.main import main as siwnet

pytest.importorskip("model_signing")
onnx = pytest.importorskip("onnx")

ICY_FRAME = "000003.jpg"  # the example frame of low friction (0.187 with the bundled model)


@pytest.fixture
def signed(tmp_path, repo_root, signing_key, sign_files):
    """Copies of the bundled fp32 model and example camera, signed with the fleet key."""
    private, _ = signing_key()
    model, camera = tmp_path / "siwnet-demo.onnx", tmp_path / "camera.yaml"
    shutil.copy(repo_root / "models" / "siwnet-demo.onnx", model)
    shutil.copy(repo_root / "examples" / "camera.yaml", camera)
    sign_files(model, camera, key=private)
    return model, camera


@pytest.fixture
def no_sessions(monkeypatch):
    """The onnxruntime sessions opened meanwhile (a list that stays empty when a file is refused first)."""
    opened = []
    real = ort.InferenceSession

    def spy(*args, **kwargs):
        opened.append(args[0] if args else kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(ort, "InferenceSession", spy)
    return opened


def run_infer(capsys, *args) -> tuple[int, list[str], str]:
    code = infer.main([*map(str, args)])
    captured = capsys.readouterr()
    return code, captured.err.strip().splitlines(), captured.out


def restamp_with_another_bias(model: Path) -> None:
    """The attacker's model: the point head's bias changed, the known answers and graph hash stamped again."""
    from siwnet.export.self_test import stamp_self_test

    proto = onnx.load(str(model))
    bias = next(i for i in proto.graph.initializer if i.name.endswith("regressor.0.bias"))
    value = onnx.numpy_helper.to_array(bias) + np.float32(3.0)
    bias.CopyFrom(onnx.numpy_helper.from_array(value.astype(np.float32), bias.name))
    stamp_self_test(proto, proto)
    onnx.save(proto, str(model))


def move_roi(camera: Path) -> None:
    """The camera file rewritten, valid, with its ROI 40 pixels nearer the car (its warp to match)."""
    from siwnet.calibration.create import calibration_from_points
    from siwnet.calibration.reading import load_calibration
    from siwnet.calibration.writing import save_calibration

    calibration = load_calibration(camera)
    points = calibration.roi_image_points + np.array([0.0, 40.0])
    save_calibration(
        calibration_from_points(calibration.image_size, points, calibration.bev_size, calibration.camera_name), camera
    )


def test_sign_then_verify_says_valid_or_invalid_in_one_line(signed, signing_key, capsys, tmp_path):
    model, camera = signed
    _, public = signing_key()
    _, stranger = signing_key("stranger")
    assert siwnet(["verify", str(model), str(camera), "--trusted-key", str(public)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == [f"valid: {model} (signature {model}.sig)", f"valid: {camera} (signature {camera}.sig)"]
    assert siwnet(["verify", str(model), "--trusted-key", str(stranger)]) == 2
    assert capsys.readouterr().out.splitlines() == [
        f"invalid: {model}: file is signed by another key, not by a trusted one (trusted: {stranger})"
    ]
    assert siwnet(["verify", str(model)]) == 2  # no key, no verdict
    assert "no trusted key" in capsys.readouterr().err
    # A file that cannot be signed does not stop the others; a public key is no signing key.
    fresh = tmp_path / "fresh.yaml"
    fresh.write_bytes(camera.read_bytes())
    private, _ = signing_key()
    assert siwnet(["sign", str(tmp_path / "missing.yaml"), str(fresh), "--key", str(private)]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip().splitlines() == [
        f"siwnet sign: {tmp_path / 'missing.yaml'}: not found (or not a regular file)"
    ]
    assert Path(f"{fresh}.sig").is_file() and not (tmp_path / "missing.yaml.sig").exists()
    assert siwnet(["sign", str(fresh), "--key", str(public)]) == 2
    assert "not a PEM private key" in capsys.readouterr().err


def test_a_signed_model_and_camera_run_as_without_a_policy(signed, signing_key, capsys, repo_root, no_sessions):
    model, camera = signed
    _, public = signing_key()
    frame = repo_root / "examples" / "frames" / ICY_FRAME
    code, err, trusted = run_infer(capsys, frame, "--model", model, "--calib", camera, "--trusted-key", public, "-q")
    assert code == 0, err
    code, _, plain = run_infer(capsys, frame, "--model", model, "--calib", camera, "-q")
    assert code == 0 and trusted == plain and ",ok,0.18" in plain
    assert len(no_sessions) == 2 and isinstance(no_sessions[0], bytes)  # the checked bytes, not the path


@pytest.mark.parametrize(
    "case",
    [
        "unsigned model",
        "another key",
        "changed model",
        "restamped model",
        "unsigned camera",
        "moved camera",
        "bundled camera",
    ],
)
def test_siwnet_infer_refuses_what_the_policy_does_not_trust(
    case, signed, signing_key, sign_files, capsys, repo_root, tmp_path, no_sessions
):
    model, camera = signed
    _, public = signing_key()
    frame = repo_root / "examples" / "frames" / ICY_FRAME
    calib = ["--calib", camera]
    culprit, reason = model, "changed after signing"
    if case == "unsigned model":
        Path(f"{model}.sig").unlink()
        reason = "model has no signature (siwnet-demo.onnx.sig missing)"
    elif case == "another key":
        sign_files(model, key=signing_key("stranger")[0])
        reason = "model is signed by another key"
    elif case == "changed model":
        model.write_bytes(model.read_bytes() + b"\0")
    elif case == "restamped model":
        restamp_with_another_bias(model)
        # Without a policy the attacker's model passes its own self-test and answers ok, wrongly.
        code, _, out = run_infer(capsys, frame, "--model", model, *calib, "-q")
        assert code == 0 and ",ok," in out and ",ok,0.18" not in out
        no_sessions.clear()
    elif case == "unsigned camera":
        Path(f"{camera}.sig").unlink()
        culprit, reason = camera, "camera file has no signature"
    elif case == "moved camera":
        move_roi(camera)
        code, _, out = run_infer(capsys, frame, "--model", model, *calib, "-q")
        assert code == 0 and ",ok," in out  # a valid camera file, of another ROI: runs without a policy
        no_sessions.clear()
        culprit = camera
    else:  # the bundled camera of a plain model given no --calib is held to the policy too
        calib, culprit, reason = (
            [],
            Path(repo_root / "cameras" / "seeingthroughfog_stereo_left.yaml"),
            "camera file has no signature",
        )
    out = tmp_path / "results.csv"
    code, err, _ = run_infer(capsys, frame, "--model", model, *calib, "--trusted-key", public, "-o", out)
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"siwnet-infer: {culprit.resolve() if not calib else culprit}: "), err
    assert reason in err[0]
    assert not out.exists()
    if case != "bundled camera":
        assert no_sessions == []  # refused before onnxruntime saw a byte


def test_the_policy_comes_from_the_environment(signed, signing_key, repo_root, tmp_path):
    """SIWNET_TRUSTED_KEYS, as the systemd unit and the image set it: a path list, os.pathsep-separated."""
    model, camera = signed
    _, public = signing_key()
    _, stranger = signing_key("stranger")
    command = [
        str(Path(sys.executable).with_name("siwnet-infer")),
        str(repo_root / "examples" / "frames" / ICY_FRAME),
        "--model",
        str(model),
        "--calib",
        str(camera),
        "-q",
    ]
    environment = {**os.environ, "SIWNET_TRUSTED_KEYS": f"{stranger}{os.pathsep}{public}"}
    ran = subprocess.run(command, capture_output=True, text=True, env=environment, timeout=120)
    assert ran.returncode == 0 and ",ok,0.18" in ran.stdout, ran.stderr
    environment["SIWNET_TRUSTED_KEYS"] = str(stranger)
    ran = subprocess.run(command, capture_output=True, text=True, env=environment, timeout=120)
    assert ran.returncode == 2 and ran.stdout == ""
    assert ran.stderr.strip().splitlines() == [
        f"siwnet-infer: {model}: model is signed by another key, not by a trusted one (trusted: {stranger})"
    ]


def test_bake_refuses_unsigned_inputs_and_a_baked_model_carries_its_camera(
    signed, signing_key, sign_files, capsys, repo_root, tmp_path
):
    model, camera = signed
    private, public = signing_key()
    baked = tmp_path / "baked.onnx"
    unsigned = tmp_path / "unsigned.yaml"
    unsigned.write_bytes(camera.read_bytes())
    assert siwnet(["bake", str(model), "--calib", str(unsigned), "-o", str(baked), "--trusted-key", str(public)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"siwnet bake: {unsigned}: camera file has no signature (unsigned.yaml.sig missing); "
        "sign it with `siwnet sign` or run a signed one"
    ]
    assert not baked.exists()
    assert siwnet(["bake", str(model), "--calib", str(camera), "-o", str(baked), "--trusted-key", str(public)]) == 0
    assert "is not signed" in capsys.readouterr().out
    frame = repo_root / "examples" / "frames" / ICY_FRAME
    code, err, _ = run_infer(capsys, frame, "--model", baked, "--trusted-key", public)
    assert code == 2 and "model has no signature" in err[0]
    sign_files(baked, key=private)
    code, err, out = run_infer(capsys, frame, "--model", baked, "--trusted-key", public, "-q")
    assert code == 0 and ",ok,0.18" in out, err
    # The camera inside the model rewritten with its hash: the model is no longer the one signed.
    proto = onnx.load(str(baked))
    metadata = {p.key: p for p in proto.metadata_props}
    moved = metadata["siwnet.calibration"].value.replace("- [718.9", "- [758.9", 1)
    assert moved != metadata["siwnet.calibration"].value
    from siwnet.model_contract import calibration_sha256

    metadata["siwnet.calibration"].value = moved
    metadata["siwnet.calibration_sha256"].value = calibration_sha256(moved.encode("utf-8"))
    onnx.save(proto, str(baked))
    code, err, _ = run_infer(capsys, frame, "--model", baked, "--trusted-key", public)
    assert code == 2 and err == [
        f"siwnet-infer: {baked}: model was changed after signing (its SHA-256 is not the "
        "signed one); use the file as it was signed, or sign the new one"
    ]


def test_eval_stream_and_calibrate_web_refuse_an_unsigned_file(signed, signing_key, capsys, repo_root, tmp_path):
    model, camera = signed
    _, public = signing_key()
    Path(f"{camera}.sig").unlink()
    key = ["--trusted-key", str(public)]
    assert (
        siwnet(
            [
                "eval",
                "--model",
                str(model),
                "--data",
                str(repo_root / "examples" / "labels.csv"),
                "--calib",
                str(camera),
                *key,
            ]
        )
        == 2
    )
    assert capsys.readouterr().err.strip().splitlines() == [
        f"siwnet eval: {camera}: camera file has no signature (camera.yaml.sig missing); "
        "sign it with `siwnet sign` or run a signed one"
    ]
    stream = subprocess.run(
        [
            sys.executable,
            "-m",
            "siwnet.commands.stream",
            str(repo_root / "examples" / "frames"),
            "--model",
            str(model),
            "--calib",
            str(camera),
            *key,
            "--duration",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert stream.returncode == 2 and stream.stdout == ""
    assert stream.stderr.strip().splitlines() == [
        f"siwnet-stream: {camera}: camera file has no signature "
        "(camera.yaml.sig missing); sign it with `siwnet sign` or run a "
        "signed one"
    ]
    frame = repo_root / "examples" / "frames" / ICY_FRAME
    assert siwnet(["calibrate", "web", str(frame), "--calib", str(camera), "-o", str(tmp_path / "out.yaml"), *key]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"siwnet calibrate web: {camera}: camera file has no signature"), err


def test_the_check_imports_cryptography_only_and_no_policy_imports_nothing_new(
    signed, signing_key, repo_root, tmp_path
):
    """The footprint on a board: under a policy the check needs cryptography, never the model-signing library
    (0.5 s to import, benchmarks/README.md); without one, nothing of the [signing] extra is imported."""
    model, camera = signed
    _, public = signing_key()
    frame = repo_root / "examples" / "frames" / ICY_FRAME
    code = (
        "import sys; from siwnet.commands import infer; rc = infer.main(sys.argv[1:]); "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'cryptography', 'model_signing', 'sigstore', "
        "'OpenSSL'})); sys.exit(rc)"
    )
    arguments = [str(frame), "--model", str(model), "--calib", str(camera), "-q", "-o", str(tmp_path / "out.csv")]
    environment = {k: v for k, v in os.environ.items() if k != "SIWNET_TRUSTED_KEYS"}
    for extra, imported in (([], "[]"), (["--trusted-key", str(public)], "['cryptography']")):
        ran = subprocess.run(
            [sys.executable, "-c", code, *arguments, *extra],
            capture_output=True,
            text=True,
            env=environment,
            timeout=120,
        )
        assert ran.returncode == 0, ran.stderr
        assert ran.stdout.strip() == imported
