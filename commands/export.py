"""`siwnet export`: a checkpoint -> an ONNX model that keeps the model contract."""

from __future__ import annotations

import argparse
import sys

from siwnet.calibration.calibration import FrameError
from siwnet.calibration.reading import load_calibration
from siwnet.commands.output_path import check_output_path, write_failure
from siwnet.export import ExportError
from siwnet.export.activation_frames import load_activation_frames
from siwnet.export.conformal_scale import fit_sigma_scale
from siwnet.export.drift import HeldOutFramesError
from siwnet.export.onnx_export import export_onnx
from siwnet.export.quantize import QUANTIZATION_BY_ACTIVATIONS, export_int8
from siwnet.labelled.labels import LabelsError
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL, QUANTIZATION_KEY
from siwnet.regular_files import OutputError
from siwnet.training.checkpoint import CheckpointError, load_checkpoint


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="siwnet checkpoint (from `siwnet train` or `siwnet import-reference`)")
    parser.add_argument("-o", "--output", required=True, help="ONNX model to write")
    parser.add_argument(
        "--interval-level",
        type=float,
        default=DEFAULT_INTERVAL_LEVEL,
        help=f"probability of the interval (default {DEFAULT_INTERVAL_LEVEL:g})",
    )
    parser.add_argument(
        "--sigma-scale", type=float, default=1.0, help="multiplies sigma before the interval is computed (default 1)"
    )
    parser.add_argument(
        "--conformal-set",
        metavar="LABELS_CSV",
        help="fit the sigma scale on this labelled set, split-conformal: the interval covers its "
        "level on frames like these (needs at least ceil(level / (1 - level)) frames: 9 at 0.9)",
    )
    parser.add_argument("--recalibrate", dest="conformal_set", help=argparse.SUPPRESS)
    parser.add_argument(
        "--calib", help="camera calibration file for full frames in the labelled sets (else they are BEVs)"
    )
    parser.add_argument(
        "--quantize",
        action="store_true",
        help="static int8 model (QDQ); needs --activation-frames; refused if it drifts from fp32",
    )
    parser.add_argument("--int8", dest="quantize", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument(
        "--activation-frames",
        metavar="CSV_OR_DIR",
        help="labels CSV or folder of frames whose activations set the int8 ranges, and the "
        "held-out frames of the drift check",
    )
    parser.add_argument("--calibration-data", dest="activation_frames", help=argparse.SUPPRESS)
    parser.add_argument(
        "--held-out-frames",
        metavar="CSV_OR_DIR",
        help="with --quantize: other frames for the int8 gate (at least 200, every road state and "
        "lighting, from their metadata.jsonl); default: a quarter of the activation frames",
    )
    parser.add_argument(
        "--activations",
        choices=("uint8", "int8"),
        help="with --quantize: uint8 activations (U8S8, the default: x86) or int8 (S8S8: Arm "
        "cores with dot-product instructions); see docs/model-contract.md",
    )
    return parser


def main(argv: list[str], prog: str = "siwnet export") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    if args.quantize != bool(args.activation_frames):
        parser.error("--quantize and --activation-frames go together: the int8 ranges come from those frames")
    if args.held_out_frames and not args.quantize:
        parser.error("--held-out-frames are the int8 gate's frames: they need --quantize")
    if args.activations and not args.quantize:
        parser.error("--activations chooses the int8 model's activation type: it needs --quantize")
    try:
        check_output_path(args.output)  # before minutes of tracing and checking
        checkpoint = load_checkpoint(args.checkpoint)
        # Only the labelled sets (conformal set, activation frames) are warped with the camera's calibration.
        needs_camera = args.calib and (args.conformal_set or args.quantize)
        calibration = load_calibration(args.calib) if needs_camera else None
        sigma_scale = args.sigma_scale
        if args.conformal_set:
            fitted, before, after = fit_sigma_scale(checkpoint, args.conformal_set, calibration, args.interval_level)
            sigma_scale = fitted.scale
            print(
                f"sigma scale {sigma_scale:.4f}, {fitted.describe(args.interval_level)}: "
                f"{args.interval_level:g} interval coverage on {args.conformal_set} ({fitted.frames} distinct frames) "
                f"{before:.3f} -> {after:.3f}"
            )
        if args.quantize:
            return _export_int8(
                checkpoint,
                args.output,
                args.activation_frames,
                args.held_out_frames,
                calibration,
                args.interval_level,
                sigma_scale,
                args.activations or "uint8",
            )
        report = export_onnx(checkpoint, args.output, args.interval_level, sigma_scale)
    except HeldOutFramesError as error:
        print(f"{prog}: {error}; with --held-out-frames CSV they come from a set of their own", file=sys.stderr)
        return 2
    except (CheckpointError, ExportError, LabelsError, FrameError, OutputError, ValueError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # the model file could not be written (disk full, removed folder)
        print(f"{prog}: {write_failure(args.output, error)}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}; parity with PyTorch: {report.describe()}")
    return 0


def _export_int8(
    checkpoint,
    output: str,
    activation_frames: str,
    held_out_frames: str | None,
    calibration,
    interval_level: float,
    sigma_scale: float,
    activations: str,
) -> int:
    split = load_activation_frames(activation_frames, calibration, held_out_frames)
    print(f"int8 ({activations} activations): {split.describe()}")
    report = export_int8(
        checkpoint,
        output,
        split.activation_bevs,
        split.holdout_bevs,
        split.holdout_friction,
        interval_level,
        sigma_scale,
        activations,
        split.holdout_conditions,
    )
    print(
        f"wrote {output} ({QUANTIZATION_KEY} {QUANTIZATION_BY_ACTIVATIONS[activations]}); "
        f"int8 gate passed, drift from fp32 {report.describe()}"
    )
    return 0
