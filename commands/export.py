"""`siwnet export`: a checkpoint -> an ONNX model that keeps the model contract."""

from __future__ import annotations

import argparse
import sys

from siwnet.calibration.reading import load_calibration
from siwnet.commands.output_path import OutputPathError, check_output_path, write_failure
from siwnet.export.calibration_set import load_split
from siwnet.export.onnx_export import ExportError, export_onnx
from siwnet.export.quantize import QUANTIZATION_BY_ACTIVATIONS, export_int8
from siwnet.export.recalibrate import sigma_scale_for
from siwnet.labelled.bev_source import BevLoadError
from siwnet.labelled.labels import LabelsError
from siwnet.training.checkpoint import CheckpointError, load_checkpoint


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="siwnet checkpoint (from `siwnet train` or `siwnet import-reference`)")
    parser.add_argument("-o", "--output", required=True, help="ONNX model to write")
    parser.add_argument("--interval-level", type=float, default=0.9, help="probability of the interval (default 0.9)")
    parser.add_argument("--sigma-scale", type=float, default=1.0,
                        help="multiplies sigma before the interval is computed (default 1)")
    parser.add_argument("--recalibrate", metavar="VAL_CSV",
                        help="fit the sigma scale on this labelled set, split-conformal: the interval covers its "
                        "level on frames like these (needs at least ceil(level / (1 - level)) frames: 9 at 0.9)")
    parser.add_argument("--calib", help="camera file for full frames in the labelled sets (else they are BEVs)")
    parser.add_argument("--int8", action="store_true",
                        help="static INT8 model (QDQ); needs --calibration-data; refused if it drifts from fp32")
    parser.add_argument("--calibration-data", metavar="CSV_OR_DIR",
                        help="labels CSV or folder of frames for the int8 activation ranges and the drift check")
    parser.add_argument("--activations", choices=("uint8", "int8"),
                        help="with --int8: uint8 activations (U8S8, the default: x86) or int8 (S8S8: Arm "
                             "cores with dot-product instructions); see docs/model-contract.md")
    return parser


def main(argv: list[str], prog: str = "siwnet export") -> int:
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    if args.int8 != bool(args.calibration_data):
        parser.error("--int8 and --calibration-data go together: the int8 model is calibrated on that data")
    if args.activations and not args.int8:
        parser.error("--activations chooses the int8 model's activation type: it needs --int8")
    try:
        check_output_path(args.output)  # before minutes of tracing and checking
        checkpoint = load_checkpoint(args.checkpoint)
        # Only the labelled sets (recalibration, int8 data) are warped with the camera file.
        needs_camera = args.calib and (args.recalibrate or args.int8)
        calibration = load_calibration(args.calib) if needs_camera else None
        sigma_scale = args.sigma_scale
        if args.recalibrate:
            fitted, before, after = sigma_scale_for(checkpoint, args.recalibrate, calibration, args.interval_level)
            sigma_scale = fitted.scale
            print(f"sigma scale {sigma_scale:.4f}, {fitted.describe(args.interval_level)}: "
                  f"{args.interval_level:g} interval coverage on {args.recalibrate} {before:.3f} -> {after:.3f}")
        if args.int8:
            return _export_int8(checkpoint, args.output, args.calibration_data, calibration, args.interval_level,
                                sigma_scale, args.activations or "uint8")
        report = export_onnx(checkpoint, args.output, args.interval_level, sigma_scale)
    except (CheckpointError, ExportError, LabelsError, BevLoadError, OutputPathError, ValueError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # the model file could not be written (disk full, removed folder)
        print(f"{prog}: {write_failure(args.output, error)}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}; parity with PyTorch: {report.describe()}")
    return 0


def _export_int8(checkpoint, output: str, calibration_data: str, calibration, interval_level: float,
                 sigma_scale: float, activations: str) -> int:
    split = load_split(calibration_data, calibration)
    print(f"int8 ({activations} activations): {split.describe()}")
    report = export_int8(checkpoint, output, split.calibration_bevs, split.holdout_bevs, split.holdout_friction,
                         interval_level, sigma_scale, activations)
    print(f"wrote {output} (siwnet.quantization {QUANTIZATION_BY_ACTIVATIONS[activations]}); "
          f"drift from fp32 {report.describe()}")
    return 0
