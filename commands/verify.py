"""`siwnet verify`: is FILE.sig a valid signature of FILE by one of the trusted keys? One line.

    siwnet verify models/siwnet-demo.onnx --trusted-key fleet.pub

The check the trust policy makes at load (docs/signing.md). Exit codes: 0 valid, 2 invalid
(no signature, another key, changed after signing) or a key that cannot be used.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siwnet.commands import options
from siwnet.commands.options import UsageError
from siwnet.text_escape import escape_text
from siwnet.trust import UntrustedFileError, signature_path


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE", help="model or camera files (FILE.sig beside)")
    options.add_trust(parser)
    return parser


def main(argv: list[str], prog: str = "siwnet verify") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        policy = options.trust_policy(args.trusted_key)
        if policy is None:
            raise UsageError("no trusted key: give --trusted-key PUBLIC.pem (or set SIWNET_TRUSTED_KEYS)")
    except UsageError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    invalid = 0
    for path in args.files:
        try:
            policy.read_checked(path, "file")
        except UntrustedFileError as error:
            print(f"invalid: {escape_text(str(error))}")
            invalid += 1
            continue
        print(f"valid: {escape_text(str(path))} (signature {escape_text(str(signature_path(path)))})")
    return 2 if invalid else 0
