"""The trust policy at load: only models and camera files signed by a trusted key run.

A policy is a list of public keys (`--trusted-key PUBLIC.pem`, repeatable, and the
SIWNET_TRUSTED_KEYS environment variable, a list of paths separated by os.pathsep). Under
a policy, every model and camera file must carry FILE.sig, a signature in the OpenSSF
model-signing format (key mode: a Sigstore bundle holding a DSSE envelope over an in-toto
statement of the file's SHA-256) made by one of the keys (`siwnet sign`). Without a
policy nothing here runs and nothing changes.

The signature is checked against the bytes that are then used: a file is read once
(`read_signed`), checked (`TrustPolicy.check`) and those same bytes go on to onnxruntime
or the calibration parser, so the file cannot be swapped between check and use.

Verification needs only the `cryptography` package (the [signing] extra): the model-signing
library itself costs about 0.35 s to import on a 2-core board (benchmarks/README.md), while
the format is small enough to check here. tests/runtime/test_trust.py holds this reader to
what model-signing writes and verifies.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from siwnet.regular_files import NotARegularFileError, open_regular

TRUSTED_KEYS_VARIABLE = "SIWNET_TRUSTED_KEYS"
SIGNATURE_SUFFIX = ".sig"
MAX_SIGNATURE_BYTES = 1 << 20
MAX_KEY_BYTES = 64 * 1024
MAX_FILE_BYTES = 1 << 30  # a SIWNet model is 5 to 25 MB: a larger file is not read into memory to be hashed
# What model-signing 1.1.1 writes in key mode for one file.
BUNDLE_MEDIA_TYPE = "application/vnd.dev.sigstore.bundle.v0.3+json"
PAYLOAD_TYPE = "application/vnd.in-toto+json"
STATEMENT_TYPE = "https://in-toto.io/Statement/v1"
PREDICATE_TYPE = "https://model_signing/signature/v1.0"
SINGLE_FILE_RESOURCE = "."  # model-signing's name for the one file of a file signature
SIGNING_EXTRA = "pip install 'siwnet[signing]'"


class TrustError(ValueError):
    """A trust policy that cannot be set up (a key file missing or not an EC public key); one line."""


class UntrustedFileError(ValueError):
    """A model or camera file that the policy refuses; one line naming the file and why."""


def signature_path(path: str | os.PathLike[str]) -> Path:
    """FILE.sig beside FILE."""
    path = Path(path)
    return path.with_name(path.name + SIGNATURE_SUFFIX)


@dataclass(frozen=True)
class SignedFile:
    """A file's bytes and its signature's (None: no FILE.sig), read once; `name` is the file as messages say it.

    It travels as it is to a fleet's actors, which check it again with the same policy."""

    name: str
    data: bytes
    signature: bytes | None


def read_signed(path: str | os.PathLike[str], max_bytes: int = MAX_FILE_BYTES) -> SignedFile:
    """The file and its FILE.sig, each read once; UntrustedFileError when the file cannot be read."""
    path = Path(path)
    try:
        # Opened without waiting: a FIFO or device put in a file's place is refused, never read from.
        with open_regular(path, "rb") as stream:
            data = stream.read(max_bytes + 1)
    except FileNotFoundError:
        raise UntrustedFileError(f"{path}: not found") from None
    except NotARegularFileError:
        raise UntrustedFileError(f"{path}: not a regular file") from None
    except OSError as error:
        raise UntrustedFileError(f"{path}: cannot be read ({error.strerror or error})") from None
    if len(data) > max_bytes:
        raise UntrustedFileError(f"{path}: larger than {max_bytes} bytes")
    signature: bytes | None = None
    sig_path = signature_path(path)
    try:
        with open_regular(sig_path, "rb") as stream:
            signature = stream.read(MAX_SIGNATURE_BYTES + 1)
    except FileNotFoundError:
        signature = None
    except OSError as error:
        raise UntrustedFileError(
            f"{path}: its signature {sig_path} cannot be read ({error.strerror or error})"
        ) from None
    return SignedFile(str(path), data, signature)


@dataclass(frozen=True)
class TrustedKey:
    """One trusted public key: where it came from (for messages) and its PEM text."""

    source: str
    pem: bytes

    @property
    def hint(self) -> str:
        """model-signing's key hint: the SHA-256 of the key's PEM (SubjectPublicKeyInfo) text."""
        return hashlib.sha256(_public_key(self).public_bytes(*_pem_spki())).hexdigest()


@dataclass(frozen=True)
class TrustPolicy:
    """The keys whose signatures are trusted; `check` refuses anything else. Picklable (for Ray actors)."""

    keys: tuple[TrustedKey, ...]
    _loaded: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __getstate__(self) -> dict[str, Any]:
        return {"keys": self.keys}  # the loaded key objects are rebuilt where the policy lands

    def __setstate__(self, state: dict[str, Any]) -> None:
        object.__setattr__(self, "keys", state["keys"])
        object.__setattr__(self, "_loaded", {})

    @classmethod
    def from_files(cls, paths: Sequence[str | os.PathLike[str]]) -> TrustPolicy:
        """A policy of the PEM public keys at `paths`; TrustError (one line) for a key that is not usable."""
        keys = []
        for path in paths:
            try:
                with open_regular(path, "rb") as stream:
                    pem = stream.read(MAX_KEY_BYTES + 1)
            except OSError as error:
                raise TrustError(f"trusted key {path}: cannot be read ({error.strerror or error})") from None
            if len(pem) > MAX_KEY_BYTES:
                raise TrustError(f"trusted key {path}: larger than {MAX_KEY_BYTES} bytes; not a PEM public key")
            keys.append(TrustedKey(str(path), pem))
        return cls.from_pem(*keys)

    @classmethod
    def from_pem(cls, *keys: TrustedKey) -> TrustPolicy:
        """A policy of these keys; TrustError now, not at the first file, for a key that is not usable."""
        if not keys:
            raise TrustError("a trust policy needs at least one public key")
        for key in keys:
            _public_key(key)
        return cls(tuple(keys))

    def check(self, signed: SignedFile, what: str) -> bytes:
        """The file's bytes when its signature is by a trusted key and matches them; UntrustedFileError
        (one line: which file, and no signature / another key / changed after signing) otherwise.
        what: "model" or "camera file", for the message."""
        where = f"{signed.name}: {what}"
        if signed.signature is None:
            raise UntrustedFileError(
                f"{where} has no signature ({signature_path(signed.name).name} missing); "
                "sign it with `siwnet sign` or run a signed one"
            )
        envelope, hint = _read_bundle(signed.signature, where)
        statement = self._verified_statement(envelope, hint, where)
        signed_digest = _signed_sha256(statement, where)
        if hashlib.sha256(signed.data).hexdigest() != signed_digest:
            raise UntrustedFileError(
                f"{where} was changed after signing (its SHA-256 is not the signed one); "
                "use the file as it was signed, or sign the new one"
            )
        return signed.data

    def read_checked(self, path: str | os.PathLike[str], what: str, max_bytes: int = MAX_FILE_BYTES) -> bytes:
        """read_signed then check: the bytes of a trusted file, read once."""
        return self.check(read_signed(path, max_bytes), what)

    def _verified_statement(self, envelope: Mapping[str, Any], hint: str | None, where: str) -> Mapping[str, Any]:
        """The in-toto statement, once its DSSE signature verifies with a trusted key."""
        exceptions, _, _, ec = _crypto()
        payload = _base64(envelope.get("payload"), where, "payload")
        signature = _base64(envelope["signatures"][0].get("sig"), where, "signature")
        candidates = [key for key in self.keys if hint is None or self._hint(key) == hint]
        if not candidates:
            raise UntrustedFileError(f"{where} is signed by another key, not by a trusted one ({self._sources()})")
        message = _pae(payload)
        for key in candidates:
            public_key = self._key(key)
            try:
                public_key.verify(signature, message, ec.ECDSA(_hash_for(public_key)))
                break
            except exceptions.InvalidSignature:
                continue
        else:
            if hint is None:
                raise UntrustedFileError(f"{where} is signed by another key, not by a trusted one ({self._sources()})")
            raise UntrustedFileError(
                f"{where}: its signature does not verify with the trusted key "
                f"{candidates[0].source} (the signature file was changed after signing)"
            )
        try:
            statement = json.loads(payload)
        except (UnicodeDecodeError, ValueError):
            raise UntrustedFileError(f"{where}: its signed statement is not JSON") from None
        if not isinstance(statement, dict):
            raise UntrustedFileError(f"{where}: its signed statement is not an in-toto statement")
        return statement

    def _sources(self) -> str:
        return "trusted: " + ", ".join(key.source for key in self.keys)

    def _key(self, key: TrustedKey) -> Any:
        if key.source not in self._loaded:
            self._loaded[key.source] = _public_key(key)
        return self._loaded[key.source]

    def _hint(self, key: TrustedKey) -> str:
        name = "hint:" + key.source
        if name not in self._loaded:
            self._loaded[name] = key.hint
        hint: str = self._loaded[name]
        return hint


def policy_from(
    trusted_keys: Sequence[str | os.PathLike[str]] | None, environ: Mapping[str, str] = os.environ
) -> TrustPolicy | None:
    """The policy of the --trusted-key files and SIWNET_TRUSTED_KEYS together; None when neither names a key."""
    paths: list[str | os.PathLike[str]] = list(trusted_keys or [])
    paths += [entry for entry in environ.get(TRUSTED_KEYS_VARIABLE, "").split(os.pathsep) if entry.strip()]
    if not paths:
        return None
    return TrustPolicy.from_files(paths)


def _read_bundle(data: bytes, where: str) -> tuple[Mapping[str, Any], str | None]:
    """The DSSE envelope of a model-signing bundle and its key hint; UntrustedFileError if it is none."""
    unreadable = f"{where}: its signature is not a model-signing signature"
    if len(data) > MAX_SIGNATURE_BYTES:
        raise UntrustedFileError(f"{unreadable} (larger than {MAX_SIGNATURE_BYTES} bytes)")
    try:
        bundle = json.loads(data)
    except (UnicodeDecodeError, ValueError):
        raise UntrustedFileError(f"{unreadable} (not JSON)") from None
    if not isinstance(bundle, dict) or bundle.get("mediaType") != BUNDLE_MEDIA_TYPE:
        raise UntrustedFileError(f"{unreadable} (expected a {BUNDLE_MEDIA_TYPE} bundle)")
    envelope = bundle.get("dsseEnvelope")
    if not isinstance(envelope, dict) or envelope.get("payloadType") != PAYLOAD_TYPE:
        raise UntrustedFileError(f"{unreadable} (expected a DSSE envelope of an in-toto statement: key mode)")
    signatures = envelope.get("signatures")
    if not (isinstance(signatures, list) and len(signatures) == 1 and isinstance(signatures[0], dict)):
        raise UntrustedFileError(f"{unreadable} (expected one signature in its envelope)")
    material = bundle.get("verificationMaterial")
    public_key = material.get("publicKey") if isinstance(material, dict) else None
    hint = public_key.get("hint") if isinstance(public_key, dict) else None
    if public_key is None or (hint is not None and not isinstance(hint, str)):
        raise UntrustedFileError(f"{unreadable} (no public key hint: a certificate or Sigstore signature?)")
    return envelope, hint or None


def _signed_sha256(statement: Mapping[str, Any], where: str) -> str:
    """The SHA-256 (hex) a verified single-file statement gives for the file's bytes."""
    wrong = f"{where}: its signature is not one of a single file"
    predicate = statement.get("predicate")
    subjects = statement.get("subject")
    if (
        statement.get("_type") != STATEMENT_TYPE
        or statement.get("predicateType") != PREDICATE_TYPE
        or not isinstance(predicate, dict)
        or not isinstance(subjects, list)
        or len(subjects) != 1
    ):
        raise UntrustedFileError(f"{wrong} (not a model-signing v1.0 statement)")
    serialization = predicate.get("serialization")
    resources = predicate.get("resources")
    if not (
        isinstance(serialization, dict)
        and serialization.get("method") == "files"
        and serialization.get("hash_type") == "sha256"
        and isinstance(resources, list)
        and len(resources) == 1
        and isinstance(resources[0], dict)
        and resources[0].get("name") == SINGLE_FILE_RESOURCE
        and resources[0].get("algorithm") == "sha256"
        and isinstance(resources[0].get("digest"), str)
    ):
        raise UntrustedFileError(f"{wrong} (expected one sha256 resource: sign the file itself, not a folder)")
    digest: str = resources[0]["digest"].lower()
    try:
        root = hashlib.sha256(bytes.fromhex(digest)).hexdigest()
    except ValueError:
        raise UntrustedFileError(f"{wrong} (its digest is not hexadecimal)") from None
    subject = subjects[0]
    subject_digest = subject.get("digest") if isinstance(subject, dict) else None
    if not isinstance(subject_digest, dict) or subject_digest.get("sha256") != root:
        raise UntrustedFileError(f"{wrong} (its root digest does not match its resources)")
    return digest


def _pae(payload: bytes) -> bytes:
    """DSSE's pre-authentication encoding of an in-toto payload: what the key signs."""
    return b" ".join([f"DSSEv1 {len(PAYLOAD_TYPE)} {PAYLOAD_TYPE} {len(payload)}".encode(), payload])


def _base64(value: object, where: str, part: str) -> bytes:
    if not isinstance(value, str):
        raise UntrustedFileError(f"{where}: its signature has no {part}")
    try:
        return base64.b64decode(value, validate=True)
    except (binascii.Error, ValueError):
        raise UntrustedFileError(f"{where}: its signature's {part} is not base64") from None


def _crypto() -> tuple[Any, Any, Any, Any]:
    """cryptography's modules, imported only under a policy (the [signing] extra)."""
    try:
        from cryptography import exceptions
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
    except ImportError:
        raise TrustError(
            f"a trust policy needs the [signing] extra (cryptography is not installed): {SIGNING_EXTRA}"
        ) from None
    return exceptions, hashes, serialization, ec


def _pem_spki() -> tuple[Any, Any]:
    _, _, serialization, _ = _crypto()
    return serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo


def _public_key(key: TrustedKey) -> Any:
    """The key as an EC public key of a curve model-signing signs with; TrustError otherwise."""
    _, _, serialization, ec = _crypto()
    try:
        public_key = serialization.load_pem_public_key(key.pem)
    except (ValueError, TypeError):
        hint = (
            " (that is a private key: give the public one, e.g. `openssl ec -in KEY.pem -pubout`)"
            if b"PRIVATE KEY" in key.pem
            else ""
        )
        raise TrustError(f"trusted key {key.source}: not a PEM public key{hint}") from None
    if not isinstance(public_key, ec.EllipticCurvePublicKey) or public_key.curve.name not in (
        "secp256r1",
        "secp384r1",
        "secp521r1",
    ):
        raise TrustError(f"trusted key {key.source}: expected an EC public key on P-256, P-384 or P-521")
    return public_key


def _hash_for(public_key: Any) -> Any:
    """The hash model-signing pairs with the key's curve."""
    _, hashes, _, _ = _crypto()
    return {256: hashes.SHA256, 384: hashes.SHA384, 521: hashes.SHA512}[public_key.curve.key_size]()
