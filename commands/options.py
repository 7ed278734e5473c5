"""What the commands share: one usage error, and the command-line options that several
commands take, declared once so that their spelling, defaults and checks agree.

Each command adds the options it takes (`add_model(parser)`, ...) and checks the values
with `check_counts` before it starts any work.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from siwnet.runtime.estimator import DECODE_CHOICES
from siwnet.runtime.frames import DEFAULT_MAX_PIXELS
from siwnet.runtime.machine import usable_cores
from siwnet.trust import TRUSTED_KEYS_VARIABLE, TrustError, TrustPolicy, policy_from


class UsageError(Exception):
    """A command cannot run as asked (arguments, files): one line on stderr, exit code 2."""


def add_model(parser: argparse.ArgumentParser, *, int8: bool = True, required: bool = False) -> None:
    """--model FILE, and with int8 the exclusive --int8 (the bundled int8 model)."""
    group = parser.add_mutually_exclusive_group() if int8 else parser
    group.add_argument(
        "--model",
        type=Path,
        required=required,
        metavar="FILE",
        help="ONNX model" + ("" if required else " (default: the bundled demo model)"),
    )
    if int8:
        group.add_argument("--int8", action="store_true", help="the bundled int8 demo model (faster on CPU)")
    parser.add_argument(
        "--skip-self-test",
        action="store_true",
        help="do not check the model's graph hash and known answers when it opens (for experiments "
        "only: its numbers are then not known to hold on this CPU)",
    )


def add_trust(parser: argparse.ArgumentParser) -> None:
    """--trusted-key PUBLIC.pem (repeatable): the trust policy, with SIWNET_TRUSTED_KEYS (docs/signing.md)."""
    parser.add_argument(
        "--trusted-key",
        action="append",
        type=Path,
        metavar="PUBLIC.pem",
        help="run only models and camera files signed by this key (FILE.sig beside each; "
        f"repeatable; ${TRUSTED_KEYS_VARIABLE} adds keys: paths separated by {os.pathsep!r})",
    )


def trust_policy(trusted_keys: list[Path] | None) -> TrustPolicy | None:
    """The policy of --trusted-key and SIWNET_TRUSTED_KEYS (None: neither set); UsageError for a bad key."""
    try:
        return policy_from(trusted_keys)
    except TrustError as error:
        raise UsageError(str(error)) from None


def add_token_file(parser: argparse.ArgumentParser) -> None:
    """--token-file FILE: the token a page asks every request for; needed off loopback."""
    parser.add_argument(
        "--token-file",
        type=Path,
        metavar="FILE",
        help="a file holding the page's token (e.g. `openssl rand -hex 32`): every request must "
        "carry it; needed on any address but loopback",
    )


def page_token(token_file: Path | None, host: str, option: str) -> str | None:
    """The token a page on host asks every request for (None on loopback without --token-file); UsageError
    for a non-loopback host without one, or for a token file that holds no good token."""
    from siwnet.web.page_access import TokenFileError, is_loopback, read_token

    if token_file is not None:
        try:
            return read_token(token_file)
        except TokenFileError as error:
            raise UsageError(f"--token-file {error}") from None
    if not is_loopback(host):
        raise UsageError(
            f"{option} {host}: a page on an address other machines reach needs --token-file FILE "
            "(every request must then carry its token; docs/stream.md#pages-off-loopback)"
        )
    return None


SELF_TEST_SKIPPED_NOTE = (
    "--skip-self-test: the model's graph hash and known answers were not checked, so its numbers "
    "are not known to hold on this CPU; the outputs are marked self_test skipped"
)


def say_self_test_skipped(prog: str, file=None) -> None:
    """The one stderr line of a run whose model opens without its self-test (experiments only)."""
    print(f"{prog}: {SELF_TEST_SKIPPED_NOTE}", file=file or sys.stderr, flush=True)


def add_calibration(
    parser: argparse.ArgumentParser, *, help: str = "camera calibration file (default: the bundled camera)"
) -> None:
    parser.add_argument("--calib", type=Path, metavar="FILE", help=help)


def add_session(parser: argparse.ArgumentParser, *, threads: str = "the usable cores") -> None:
    """--provider and --threads (onnxruntime intra-op threads; None: the command's own choice)."""
    parser.add_argument(
        "--provider",
        default="cpu",
        help="execution provider: cpu (default), openvino, or any provider name this onnxruntime offers",
    )
    parser.add_argument("--threads", type=int, default=None, help=f"onnxruntime intra-op threads (default: {threads})")


def add_decode(parser: argparse.ArgumentParser, *, max_pixels: bool = True) -> None:
    """--decode (reduced JPEG decode where the calibration allows it) and --max-pixels."""
    parser.add_argument(
        "--decode",
        choices=DECODE_CHOICES,
        default="auto",
        help="auto: decode JPEGs at reduced size where the calibration allows it (default)",
    )
    if max_pixels:
        parser.add_argument(
            "--max-pixels",
            type=int,
            default=DEFAULT_MAX_PIXELS,
            metavar="PIXELS",
            help=f"refuse frames larger than this (default {DEFAULT_MAX_PIXELS:,})",
        )


def add_output(parser: argparse.ArgumentParser, *, help: str, required: bool = False, old_spelling: str = "") -> None:
    """-o/--output, with an older spelling kept working but hidden from --help."""
    parser.add_argument("-o", "--output", type=Path, required=required, metavar="FILE", help=help)
    if old_spelling:
        parser.add_argument(old_spelling, dest="output", type=Path, help=argparse.SUPPRESS)


def check_counts(**values: int | None) -> None:
    """UsageError naming the option when a count given (threads=..., max_pixels=...) is below 1."""
    for name, value in values.items():
        if value is not None and value < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be at least 1, not {value}")


def threads_or_cores(threads: int | None) -> int:
    """The --threads given, else one per usable core."""
    return threads or usable_cores()
