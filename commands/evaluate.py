"""`siwnet eval`: an ONNX model on a labelled set, scored as in the paper's Tables II-IV.

Runs the deployed pipeline (no PyTorch); see siwnet.labelled.evaluate.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from siwnet.calibration.calibration import CalibrationError
from siwnet.commands import options
from siwnet.commands.options import UsageError
from siwnet.commands.output_path import write_failure
from siwnet.labelled.evaluate import evaluate, format_table
from siwnet.labelled.labels import LabelsError
from siwnet.model_contract import ModelContractError
from siwnet.runtime.frames import FrameError
from siwnet.runtime.session import ProviderError
from siwnet.trust import UntrustedFileError


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog, description="Evaluate an ONNX model on a labelled set (MAE, RMSE, interval score, CRPS, coverage)."
    )
    options.add_model(parser, int8=False, required=True)
    parser.add_argument("--data", required=True, help="labels CSV of the test set")
    options.add_calibration(parser, help="camera file: warp full frames; without it images are already BEVs")
    options.add_trust(parser)
    parser.add_argument("--val", help="labels CSV of the validation set, for the e90 baseline's width")
    options.add_session(parser)
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--predictions", metavar="CSV", help="also write one row per frame to this CSV")
    options.add_decode(parser)
    return parser


def main(argv: list[str], prog: str = "siwnet eval") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        options.check_counts(threads=args.threads, max_pixels=args.max_pixels)
        if args.predictions and not Path(args.predictions).parent.is_dir():
            # Said before the evaluation runs, not after it.
            raise UsageError(f"cannot write {args.predictions}: folder {Path(args.predictions).parent} does not exist")
        if args.skip_self_test:
            options.say_self_test_skipped(prog)
        result = evaluate(
            args.model,
            args.data,
            args.calib,
            args.val,
            options.threads_or_cores(args.threads),
            args.predictions,
            args.decode,
            args.provider,
            args.max_pixels,
            self_test=not args.skip_self_test,
            trust=options.trust_policy(args.trusted_key),
        )
    except (
        UsageError,
        ModelContractError,
        ProviderError,
        CalibrationError,
        LabelsError,
        FrameError,
        UntrustedFileError,
        ValueError,
    ) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # the predictions file could not be written, or a file vanished while read
        line = write_failure(args.predictions, error) if args.predictions else f"{error.filename}: {error.strerror}"
        print(f"{prog}: {line}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0
