"""`siwnet export`: a checkpoint -> an ONNX model that keeps the model contract."""

from __future__ import annotations

import argparse
import sys

from siwnet.export.checkpoint import CheckpointError, load_checkpoint
from siwnet.export.onnx_export import ExportError, export_onnx


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", help="siwnet checkpoint (from `siwnet train` or `siwnet import-reference`)")
    parser.add_argument("-o", "--output", required=True, help="ONNX model to write")
    parser.add_argument("--interval-level", type=float, default=0.9, help="probability of the interval (default 0.9)")
    parser.add_argument("--sigma-scale", type=float, default=1.0,
                        help="multiplies sigma before the interval is computed (default 1)")
    return parser


def main(argv: list[str], prog: str = "siwnet export") -> int:
    args = build_parser(prog).parse_args(argv)
    try:
        checkpoint = load_checkpoint(args.checkpoint)
        report = export_onnx(checkpoint, args.output, args.interval_level, args.sigma_scale)
    except (CheckpointError, ExportError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}; parity with PyTorch: {report.describe()}")
    return 0
