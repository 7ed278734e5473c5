"""`siwnet robustness`: the corruption benchmark of an ONNX model on a labelled set (no PyTorch).

Each corruption kind at several severities, applied to the full frame before the warp:
how far the friction moves from the clean frame's, and whether the interval still covers
(siwnet.labelled.robustness). A table, `--json`, and `--plot PNG`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from siwnet.calibration.calibration import CalibrationError
from siwnet.commands import options
from siwnet.commands.options import UsageError
from siwnet.labelled import corruptions, robustness, robustness_plot
from siwnet.labelled.labels import LabelsError, read_labels
from siwnet.model_contract import ModelContractError
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.frames import FrameError
from siwnet.runtime.session import ProviderError, SessionSettings


def build_parser(prog: str) -> argparse.ArgumentParser:
    kinds = ", ".join(f"{k} ({'/'.join(f'{s:g}' for s in v)})" for k, v in corruptions.SEVERITIES.items())
    parser = argparse.ArgumentParser(
        prog=prog,
        description="How far an ONNX model's friction moves when only the "
        "camera changes: corruptions of the full frame at several severities.",
    )
    options.add_model(parser, int8=False, required=True)
    parser.add_argument("--data", required=True, help="labels CSV of the frames")
    options.add_calibration(parser)
    parser.add_argument(
        "--kinds",
        help=f"comma-separated kinds, each optionally with severities "
        f"(jpeg:60/40); default all of: {kinds}. h264 needs the [video] extra; without it it is "
        "left out of the default",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    parser.add_argument("--limit", type=int, help="only the first N frames of the labels")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--plot", type=Path, metavar="PNG", help="also draw |change| against severity to this PNG")
    options.add_session(parser)
    return parser


def main(argv: list[str], prog: str = "siwnet robustness") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        options.check_counts(threads=args.threads, limit=args.limit)
        if args.plot and not args.plot.parent.is_dir():
            raise UsageError(f"cannot write {args.plot}: folder {args.plot.parent} does not exist")
        try:
            kinds = corruptions.parse_kinds(args.kinds)
        except corruptions.CorruptionError as error:
            raise UsageError(f"--kinds: {error}") from None
        if not args.kinds and not corruptions.h264_available():
            kinds.pop("h264")
            print(f"{prog}: h264 left out (needs PyAV with libx264: pip install 'siwnet[video]')", file=sys.stderr)
        labels = read_labels(args.data)
        estimator = FrictionEstimator(
            args.model,
            args.calib,
            provider=args.provider,
            settings=SessionSettings(intra_op_threads=options.threads_or_cores(args.threads)),
            decode="full",
            self_test=not args.skip_self_test,
        )
        if estimator.calibration is None or estimator.baked is not None:
            raise UsageError(
                "the corruptions change full camera frames: give --calib, the camera file of the frames "
                "(a baked model or BEV images cannot be run here)"
            )
        result = robustness.run(estimator, labels, kinds, args.seed, args.limit)
        if args.plot:
            robustness_plot.write(result, str(args.plot))
    except (
        UsageError,
        ModelContractError,
        ProviderError,
        CalibrationError,
        LabelsError,
        FrameError,
        ValueError,
    ) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"{prog}: {error.filename or args.plot}: {error.strerror or error}", file=sys.stderr)
        return 2
    print(json.dumps(result.as_dict(), indent=2) if args.json else robustness.format_table(result))
    return 0
