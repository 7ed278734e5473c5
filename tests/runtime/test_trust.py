"""The trust policy's reader of model-signing signatures (package/trust.py), held to what model-signing
itself writes and verifies, and each way a file is refused."""

from __future__ import annotations

import base64
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from siwnet.trust import TrustError, TrustPolicy, UntrustedFileError, policy_from, read_signed, signature_path

pytest.importorskip("model_signing")
MODEL_SIGNING = [sys.executable, "-m", "model_signing"]


@pytest.fixture
def camera(tmp_path, repo_root) -> Path:
    path = tmp_path / "camera.yaml"
    path.write_bytes((repo_root / "examples" / "camera.yaml").read_bytes())
    return path


def refusal(policy: TrustPolicy, path: Path) -> str:
    with pytest.raises(UntrustedFileError) as error:
        policy.read_checked(path, "camera file")
    message = str(error.value)
    assert "\n" not in message and message.startswith(f"{path}: camera file")
    return message


def test_what_model_signing_signs_is_valid_here_and_what_siwnet_signs_is_valid_there(
    camera, signing_key, sign_files, tmp_path
):
    private, public = signing_key()
    policy = TrustPolicy.from_files([public])
    # model-signing's own command line, key mode.
    subprocess.run(
        [
            *MODEL_SIGNING,
            "sign",
            "key",
            "--private_key",
            str(private),
            "--signature",
            str(signature_path(camera)),
            str(camera),
        ],
        check=True,
        capture_output=True,
    )
    assert policy.read_checked(camera, "camera file") == camera.read_bytes()
    # siwnet sign's signature, verified by model-signing.
    other = tmp_path / "other.yaml"
    other.write_bytes(camera.read_bytes() + b"# another file\n")
    sign_files(other, key=private)
    verified = subprocess.run(
        [
            *MODEL_SIGNING,
            "verify",
            "key",
            "--public_key",
            str(public),
            "--signature",
            str(signature_path(other)),
            str(other),
        ],
        capture_output=True,
        text=True,
    )
    assert verified.returncode == 0, verified.stderr
    # One changed byte: refused by both.
    data = bytearray(other.read_bytes())
    data[len(data) // 2] ^= 0x01
    other.write_bytes(bytes(data))
    verified = subprocess.run(
        [
            *MODEL_SIGNING,
            "verify",
            "key",
            "--public_key",
            str(public),
            "--signature",
            str(signature_path(other)),
            str(other),
        ],
        capture_output=True,
        text=True,
    )
    assert verified.returncode != 0
    assert "changed after signing" in refusal(policy, other)


def test_each_refusal_says_which_file_and_why(camera, signing_key, sign_files):
    private, public = signing_key()
    _, stranger = signing_key("stranger")
    policy = TrustPolicy.from_files([public])
    assert "has no signature (camera.yaml.sig missing)" in refusal(policy, camera)
    sign_files(camera, key=private)
    assert policy.read_checked(camera, "camera file") == camera.read_bytes()
    assert "signed by another key" in refusal(TrustPolicy.from_files([stranger]), camera)
    # Two keys: a file signed by either runs.
    assert TrustPolicy.from_files([stranger, public]).read_checked(camera, "camera file")

    bundle = json.loads(signature_path(camera).read_bytes())
    envelope = bundle["dsseEnvelope"]
    # The statement swapped for one of other bytes, the signature kept: the signature no longer verifies.
    statement = json.loads(base64.b64decode(envelope["payload"]))
    statement["predicate"]["resources"][0]["digest"] = "00" * 32
    envelope["payload"] = base64.b64encode(json.dumps(statement).encode()).decode()
    signature_path(camera).write_text(json.dumps(bundle))
    assert "signature does not verify" in refusal(policy, camera)
    # The key hint removed: the signature is tried with every trusted key, and none verifies it.
    del bundle["verificationMaterial"]["publicKey"]["hint"]
    signature_path(camera).write_text(json.dumps(bundle))
    assert "signed by another key" in refusal(policy, camera)
    for garbage in (b"", b"{", b"[]", json.dumps({"mediaType": "text/plain"}).encode(), os.urandom(64)):
        signature_path(camera).write_bytes(garbage)
        assert "is not a model-signing signature" in refusal(policy, camera)


def test_the_bytes_checked_are_the_bytes_returned(camera, signing_key, sign_files):
    """read_signed reads a file once: what is checked is what the caller then uses, whatever the disk holds later."""
    private, public = signing_key()
    sign_files(camera, key=private)
    signed = read_signed(camera)
    camera.write_bytes(b"image_width: 1\n")  # swapped after the read
    assert TrustPolicy.from_files([public]).check(signed, "camera file") == signed.data != camera.read_bytes()


def test_a_fifo_in_a_file_s_place_is_refused_without_waiting(tmp_path, signing_key):
    fifo = tmp_path / "model.onnx"
    os.mkfifo(fifo)
    with pytest.raises(UntrustedFileError, match="not a regular file"):
        TrustPolicy.from_files([signing_key()[1]]).read_checked(fifo, "model")
    with pytest.raises(TrustError, match="cannot be read"):
        TrustPolicy.from_files([fifo])


def test_keys_come_from_options_and_the_environment(signing_key, tmp_path):
    _, public = signing_key()
    _, stranger = signing_key("stranger")
    assert policy_from(None, {}) is None
    assert policy_from([], {"SIWNET_TRUSTED_KEYS": ""}) is None
    both = policy_from([public], {"SIWNET_TRUSTED_KEYS": f"{stranger}{os.pathsep}"})
    assert [key.source for key in both.keys] == [str(public), str(stranger)]
    assert [key.source for key in policy_from(None, {"SIWNET_TRUSTED_KEYS": str(public)}).keys] == [str(public)]
    # A policy travels to a fleet's actors and checks there as here.
    assert pickle.loads(pickle.dumps(both)).keys == both.keys
    private, _ = signing_key()
    (tmp_path / "text.pem").write_text("not a key")
    for path, reason in (
        (tmp_path / "missing.pub", "cannot be read"),
        (private, "that is a private key"),
        (tmp_path / "text.pem", "not a PEM public key"),
    ):
        with pytest.raises(TrustError, match=reason):
            policy_from([path], {})
