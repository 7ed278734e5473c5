"""The reference implementation's two state dicts -> a siwnet checkpoint (`siwnet import-reference`).

The reference saves `RUN_base.pth` (backbone + `regressor`, the point head) and
`RUN_pi.pth` (the PI head's `net`). Keys map one to one onto siwnet.training.model.SIWNet;
the PI head's keys gain the `pi_head.` prefix.
"""

from __future__ import annotations

from siwnet.training.checkpoint import (
    REFERENCE_MEAN,
    REFERENCE_STD,
    Checkpoint,
    _plain_state_dict,
    check_state_dict,
    load_tensor_dict,
)
from siwnet.training.model import SIWNet

PI_PREFIX = "pi_head."


def reference_state_dicts(model: SIWNet) -> tuple[dict, dict]:
    """The key layout of the reference files, as this model's tensors (used by tests too)."""
    state = model.state_dict()
    base = {k: v for k, v in state.items() if not k.startswith(PI_PREFIX)}
    pi = {k[len(PI_PREFIX) :]: v for k, v in state.items() if k.startswith(PI_PREFIX)}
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
