"""`siwnet bake`: a model and a camera calibration -> one ONNX file, camera frame in, friction out.

    siwnet bake MODEL.onnx --calib CAMERA.yaml -o CAMERA-MODEL.onnx [--input bgr|rgb|nv12] [--scale K]

The baked file runs from any language onnxruntime binds (docs/deployment.md, "One file,
any language"); siwnet-infer, siwnet-stream, siwnet fleet and siwnet eval take it without --calib.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siwnet.calibration.calibration import DECODE_REDUCTIONS, CalibrationError
from siwnet.commands import options
from siwnet.commands.options import UsageError
from siwnet.commands.output_path import check_not_an_input, check_output_path, write_failure
from siwnet.export import ExportError
from siwnet.export.bake import MAX_MODEL_BYTES, bake, load_model, write_baked
from siwnet.model_contract import PIXEL_FORMATS
from siwnet.regular_files import OutputError
from siwnet.trust import TrustPolicy, UntrustedFileError

MAX_CALIBRATION_BYTES = 1 << 20


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("model", help="ONNX model of the contract (from `siwnet export`), fp32 or int8")
    parser.add_argument("--calib", required=True, metavar="FILE", help="the camera's calibration file")
    parser.add_argument("-o", "--output", required=True, metavar="FILE", help="baked ONNX model to write")
    parser.add_argument(
        "--input",
        choices=PIXEL_FORMATS,
        default="bgr",
        help="pixel format of the frames: bgr (default) or rgb [N, H, W, 3], nv12 [N, H*3/2, W]",
    )
    parser.add_argument(
        "--scale",
        type=int,
        choices=DECODE_REDUCTIONS,
        default=1,
        metavar="K",
        help="frames come at 1/K of the calibrated size (JPEGs decoded at a reduced scale): 1 (default), 2, 4 or 8",
    )
    parser.add_argument(
        "--antialias", action="store_true", help="bake the anti-aliased warp (sub-samples per BEV pixel, area average)"
    )
    options.add_trust(parser)
    return parser


def main(argv: list[str], prog: str = "siwnet bake") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        trust = options.trust_policy(args.trusted_key)
        check_output_path(args.output)
        check_not_an_input(args.output, {"model": args.model, "calibration file": args.calib})
        # Under a policy both inputs are read once, checked, and baked from the bytes checked.
        model_data = None if trust is None else trust.read_checked(args.model, "model", MAX_MODEL_BYTES)
        data = _read_calibration(args.calib, trust)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            raise CalibrationError(f"{args.calib}: not a text file (UTF-8 YAML expected)") from None
        baked, report = bake(
            load_model(args.model, model_data),
            text,
            args.input,
            args.scale,
            args.antialias,
            model_name=args.model,
            calibration_name=args.calib,
        )
        write_baked(baked, args.output)
    except (ExportError, CalibrationError, OutputError, UsageError, UntrustedFileError, ValueError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"{prog}: {write_failure(args.output, error)}", file=sys.stderr)
        return 2
    shape = "x".join(str(v) for v in ("N", *report.frame_shape))
    print(
        f"wrote {args.output}: input frame uint8 [{shape}] {report.pixel_format}"
        f"{f' at 1/{report.scale} scale' if report.scale > 1 else ''}, warp {report.warp}"
    )
    if trust is not None:
        print(
            f"{args.output} is not signed: sign it (`siwnet sign {args.output} --key KEY`) before it runs "
            "under the policy"
        )
    return 0


def _read_calibration(path: str, trust: TrustPolicy | None = None) -> bytes:
    """The calibration file's bytes (hashed into the model as they are); CalibrationError if unreadable.
    Under a trust policy: only those of a file signed by a trusted key (UntrustedFileError)."""
    if trust is not None:
        return trust.read_checked(path, "camera file", MAX_CALIBRATION_BYTES)
    try:
        if not Path(path).is_file():
            raise CalibrationError(f"{path}: calibration file not found (or not a regular file)")
        if Path(path).stat().st_size > MAX_CALIBRATION_BYTES:
            raise CalibrationError(f"{path}: larger than {MAX_CALIBRATION_BYTES} bytes; not a calibration file")
        return Path(path).read_bytes()
    except OSError as error:
        raise CalibrationError(f"{path}: cannot read the file ({error.strerror or error})") from None
