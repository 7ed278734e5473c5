"""`siwnet picture-bands`: fit a model's picture-quality bands on labelled camera frames and write them into a copy.

    siwnet picture-bands --model MODEL.onnx --data FIT/labels.csv --calib CAMERA.yaml -o MODEL-BANDS.onnx

Frames whose whole picture is hazy, dim, grainy or blurred (siwnet.picture_quality) then get an interval
widened by their band's split-conformal scale, or are refused where no scale covers. The
fitting set must not be the set a model is scored on. Any model of the contract: fp32 or int8;
bake after fitting (the baked file keeps the bands).
"""

from __future__ import annotations

import argparse
import sys

from siwnet.calibration.calibration import CalibrationError
from siwnet.commands import options
from siwnet.commands.options import UsageError
from siwnet.commands.output_path import check_not_an_input, check_output_path, write_failure
from siwnet.export import ExportError
from siwnet.export.picture_bands import DEFAULT_EDGES, GRAINY_SHARPNESS, fit, write_bands
from siwnet.labelled.labels import LabelsError, read_labels
from siwnet.model_contract import ModelContractError
from siwnet.regular_files import OutputError
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.frames import FrameError
from siwnet.runtime.session import ProviderError, SessionSettings


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    options.add_model(parser, int8=False, required=True)
    parser.add_argument("--data", required=True, help="labels CSV of the fitting frames (camera frames, one per drive)")
    options.add_calibration(parser)
    parser.add_argument("-o", "--output", required=True, metavar="FILE", help="the model with its bands, to write")
    for family, what, start in (
        ("range", "luma range p99 - p1 (8-bit levels)", "at the frame checks' limit"),
        ("brightest", "luma p99 (8-bit levels)", "at the frame checks' limit"),
        ("sharpness", "sharpness (a ratio; with such bands JPEG frames decode at full scale)", "at 0"),
        (
            "grainy",
            f"luma p99 where the sharpness is above {GRAINY_SHARPNESS:g} (a dim picture's gain noise)",
            "where the brightest bands end",
        ),
    ):
        default = ",".join(f"{edge:g}" for edge in DEFAULT_EDGES[family])
        parser.add_argument(
            f"--{family}-edges",
            default=default,
            metavar="L1,L2",
            help=f"where the bands of the whole picture's {what} end; the first starts {start} "
            f"(default {default}; none: no such bands)",
        )
    parser.add_argument("--seed", type=int, default=0, help="seed of the degradations' draws (default 0)")
    options.add_session(parser)
    return parser


def main(argv: list[str], prog: str = "siwnet picture-bands") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        options.check_counts(threads=args.threads)
        chosen = {family: getattr(args, f"{family}_edges") for family in DEFAULT_EDGES}
        edges = {m: _edges(f"--{m}-edges", text) for m, text in chosen.items() if text.strip().lower() != "none"}
        check_output_path(args.output)
        check_not_an_input(args.output, {"model": args.model, "labels CSV": args.data, "calibration file": args.calib})
        labels = read_labels(args.data)
        estimator = FrictionEstimator(
            args.model,
            args.calib,
            provider=args.provider,
            settings=SessionSettings(intra_op_threads=options.threads_or_cores(args.threads)),
            decode="full",
            self_test=not args.skip_self_test,
        )
        fitted = fit(estimator, labels, edges, args.seed)
    except (
        UsageError,
        ModelContractError,
        ProviderError,
        CalibrationError,
        LabelsError,
        FrameError,
        ExportError,
        OutputError,
        ValueError,
    ) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    level = estimator.contract.interval_level
    try:
        write_bands(args.model, fitted.bands, level, args.output)
    except (OSError, RuntimeError) as error:
        print(f"{prog}: {write_failure(args.output, error)}", file=sys.stderr)
        return 1
    print(
        f"{args.output}: {fitted.frames} frames ({fitted.refused_clean} refused clean), versions kept "
        + ", ".join(
            f"{kind} {count} (refused {fitted.refused_versions[kind]})" for kind, count in fitted.versions.items()
        )
        + f"; clean coverage {fitted.clean_coverage:.3f}, each band fitted to {fitted.coverage:.3f}"
    )
    for band in fitted.bands:
        what = "refused" if band.scale is None else f"sigma x{band.scale:g} (rank {band.rank} of {band.frames})"
        print(f"  {band.name}: {band.frames} frames, {what}")
    return 0


def _edges(flag: str, text: str) -> tuple[float, ...]:
    try:
        return tuple(float(part) for part in text.split(","))
    except ValueError:
        raise UsageError(f"{flag} {text!r}: expected comma-separated levels, e.g. 80,100, or none") from None
