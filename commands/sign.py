"""`siwnet sign`: FILE.sig beside each model or camera file, made with the fleet's private key.

    siwnet sign models/siwnet-demo.onnx cameras/front.yaml --key fleet.pem

The signature is in the OpenSSF model-signing format (key mode: a Sigstore bundle with a
DSSE envelope), made by the model-signing library, so `model_signing verify key` checks it
as `siwnet verify` and the trust policy at load do (docs/signing.md). Each signature is
checked against the file's bytes before it is written, and replaces an older one whole.
Exit codes: 0 all signed, 2 a file or the key could not be used (the others are still signed).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from siwnet.regular_files import NotARegularFileError, open_regular, replacing
from siwnet.text_escape import escape_text
from siwnet.trust import (
    SIGNING_EXTRA,
    SignedFile,
    TrustedKey,
    TrustError,
    TrustPolicy,
    UntrustedFileError,
    signature_path,
)

MAX_PRIVATE_KEY_BYTES = 64 * 1024


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE", help="model (.onnx) or camera (.yaml) files")
    parser.add_argument(
        "--key",
        required=True,
        type=Path,
        metavar="PRIVATE.pem",
        help="EC private key (P-256, P-384 or P-521, PEM, unencrypted)",
    )
    return parser


def main(argv: list[str], prog: str = "siwnet sign") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        signer, public_key = _signer(args.key)
    except TrustError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    failed = 0
    for path in args.files:
        try:
            sign_file(path, signer, public_key)
        except (TrustError, UntrustedFileError, OSError, ValueError) as error:
            message = (
                f"cannot write {signature_path(path)}: {error.strerror}"
                if isinstance(error, OSError) and error.strerror
                else str(error)
            )
            print(f"{prog}: {escape_text(message)}", file=sys.stderr)
            failed += 1
            continue
        print(f"signed {escape_text(str(path))} -> {escape_text(str(signature_path(path)))}")
    return 2 if failed else 0


def sign_file(path: Path, signer, public_key: TrustedKey) -> None:
    """Write path.sig for path; the signature is checked against the bytes read before signing."""
    if not path.is_file():
        raise UntrustedFileError(f"{path}: not found (or not a regular file)")
    if path.is_symlink():
        raise UntrustedFileError(f"{path}: is a symbolic link; sign the file it points to")
    data = path.read_bytes()
    with tempfile.TemporaryDirectory(prefix="siwnet-sign-") as folder:
        made = Path(folder) / "signature"
        try:
            signer.sign(path, made)
        except Exception as error:  # model-signing's own errors (unreadable file, ...)
            raise UntrustedFileError(
                f"{path}: model-signing could not sign it ({type(error).__name__}: "
                f"{str(error).strip().splitlines()[0][:160] if str(error).strip() else ''})"
            ) from None
        signature = made.read_bytes()
    # The file may have changed while it was hashed: the signature must be of the bytes read.
    TrustPolicy((public_key,)).check(SignedFile(str(path), data, signature), "file")
    try:
        with replacing(signature_path(path)) as stream:
            stream.write(signature)
    except NotARegularFileError as error:
        raise UntrustedFileError(f"cannot write {error}") from None


def _signer(key_path: Path):
    """model-signing's key-mode signer and the key's public half; TrustError in one line otherwise."""
    try:
        from cryptography.hazmat.primitives import serialization
        from model_signing import signing
    except ImportError as error:
        raise TrustError(f"needs the [signing] extra ({error.name} is not installed): {SIGNING_EXTRA}") from None
    try:
        with open_regular(key_path, "rb") as stream:
            pem = stream.read(MAX_PRIVATE_KEY_BYTES + 1)
    except OSError as error:
        raise TrustError(f"--key {key_path}: cannot be read ({error.strerror or error})") from None
    try:
        private_key = serialization.load_pem_private_key(pem, None)
    except TypeError:
        raise TrustError(
            f"--key {key_path}: the key is encrypted; give an unencrypted PEM key (e.g. on an offline signing machine)"
        ) from None
    except ValueError:
        raise TrustError(f"--key {key_path}: not a PEM private key") from None
    public_pem = private_key.public_key().public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
    )
    public_key = TrustedKey(f"{key_path} (its public key)", public_pem)
    TrustPolicy.from_pem(public_key)  # refuses keys model-signing does not sign with, in our words
    try:
        signer = signing.Config().use_elliptic_key_signer(private_key=key_path)
    except Exception as error:  # model-signing's own errors
        raise TrustError(f"--key {key_path}: model-signing cannot sign with it ({error})") from None
    return signer, public_key
