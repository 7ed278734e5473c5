"""`siwnet import-reference`: the reference implementation's two state dicts -> a siwnet checkpoint.

The reference saves `RUN_base.pth` (backbone + `regressor`, the point head) and
`RUN_pi.pth` (the PI head's `net`). Keys map one to one onto siwnet.export.model.SIWNet;
the PI head's keys gain the `pi_head.` prefix.
"""

from __future__ import annotations

import argparse
import sys

from siwnet.export.checkpoint import (
    REFERENCE_MEAN,
    REFERENCE_STD,
    Checkpoint,
    CheckpointError,
    _plain_state_dict,
    check_state_dict,
    load_tensor_dict,
    save_checkpoint,
)
from siwnet.export.model import SIWNet

PI_PREFIX = "pi_head."


def reference_state_dicts(model: SIWNet) -> tuple[dict, dict]:
    """The key layout of the reference files, as this model's tensors (used by tests too)."""
    state = model.state_dict()
    base = {k: v for k, v in state.items() if not k.startswith(PI_PREFIX)}
    pi = {k[len(PI_PREFIX):]: v for k, v in state.items() if k.startswith(PI_PREFIX)}
    return base, pi


def import_reference(base_path, pi_path, trained_on: str = "reference implementation") -> Checkpoint:
    expected_base, expected_pi = reference_state_dicts(SIWNet())
    base = _plain_state_dict(load_tensor_dict(base_path, "base file"), f"base file {base_path}")
    pi = _plain_state_dict(load_tensor_dict(pi_path, "PI file"), f"PI file {pi_path}")
    check_state_dict(base, expected_base, f"base file {base_path}")
    check_state_dict(pi, expected_pi, f"PI file {pi_path}")
    state = dict(base)
    state.update({PI_PREFIX + k: v for k, v in pi.items()})
    return Checkpoint(state, REFERENCE_MEAN, REFERENCE_STD, trained_on)


def main(argv: list[str], prog: str = "siwnet import-reference") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="RUN_base.pth: backbone and point head")
    parser.add_argument("--pi", required=True, help="RUN_pi.pth: prediction-interval head")
    parser.add_argument("-o", "--output", required=True, help="checkpoint to write (siwnet format)")
    parser.add_argument("--trained-on", default="reference implementation (mean/std of its training set)",
                        help="free text for the model's metadata: data set and recipe")
    args = parser.parse_args(argv)
    try:
        checkpoint = import_reference(args.base, args.pi, args.trained_on)
    except CheckpointError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    save_checkpoint(checkpoint, args.output)
    print(f"wrote {args.output} ({len(checkpoint.state_dict)} tensors, weights sha256 {checkpoint.weights_sha256()[:12]})")
    return 0
