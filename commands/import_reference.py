"""`siwnet import-reference`: the reference implementation's two state dicts -> a siwnet checkpoint."""

from __future__ import annotations

import argparse
import sys

from siwnet.commands.output_path import check_output_path, write_failure
from siwnet.regular_files import OutputError
from siwnet.training.checkpoint import CheckpointError, save_checkpoint
from siwnet.training.reference import import_reference


def main(argv: list[str], prog: str = "siwnet import-reference") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="RUN_base.pth: backbone and point head")
    parser.add_argument("--pi", required=True, help="RUN_pi.pth: prediction-interval head")
    parser.add_argument("-o", "--output", required=True, help="checkpoint to write (siwnet format)")
    parser.add_argument(
        "--trained-on",
        default="reference implementation (mean/std of its training set)",
        help="free text for the model's metadata: data set and recipe",
    )
    args = parser.parse_args(argv)
    try:
        check_output_path(args.output)
        checkpoint = import_reference(args.base, args.pi, args.trained_on)
    except (CheckpointError, OutputError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    try:
        save_checkpoint(checkpoint, args.output)
    except (OSError, RuntimeError) as error:  # torch.save reports a failed write as a RuntimeError
        size = sum(t.numel() * t.element_size() for t in checkpoint.state_dict.values())
        print(f"{prog}: {write_failure(args.output, error, needed_bytes=size)}", file=sys.stderr)
        return 2
    print(
        f"wrote {args.output} ({len(checkpoint.state_dict)} tensors, weights sha256 {checkpoint.weights_sha256()[:12]})"
    )
    return 0
