"""This project's checkpoint: the model's weights plus what the ONNX metadata needs.

A checkpoint is untrusted input: it is read with torch.load(weights_only=True) and every
entry is checked, so a pickle that would run code, or anything but plain tensors and
strings/numbers, is refused.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import torch

from siwnet.regular_files import replacing
from siwnet.training.model import SIWNet

FORMAT = "siwnet-checkpoint-1"
# Normalisation of the reference implementation (RGB, on [0, 1] pixels).
REFERENCE_MEAN = (0.39497562, 0.37916522, 0.35401782)
REFERENCE_STD = (0.12773657, 0.12749068, 0.12992096)


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used; str() is a one-line reason."""


@dataclass
class Checkpoint:
    state_dict: dict[str, torch.Tensor]
    mean: tuple[float, float, float] = REFERENCE_MEAN
    std: tuple[float, float, float] = REFERENCE_STD
    trained_on: str = "unknown"
    extra: dict = field(default_factory=dict)  # training state for --resume (plain types only)

    def model(self) -> SIWNet:
        model = SIWNet()
        check_state_dict(self.state_dict, model.state_dict(), "checkpoint")
        model.load_state_dict(self.state_dict)
        return model.eval()

    def weights_sha256(self) -> str:
        digest = hashlib.sha256()
        for name in sorted(self.state_dict):
            tensor = self.state_dict[name].detach().cpu().contiguous()
            digest.update(name.encode())
            digest.update(str(tensor.dtype).encode())
            digest.update(tensor.numpy().tobytes())
        return digest.hexdigest()


def check_state_dict(found: dict, expected: dict, what: str) -> None:
    """Keys and shapes must match exactly, and every tensor must be a dense, finite tensor of
    the expected kind (floating or integer) with its data; the error names every offending key."""
    missing = sorted(set(expected) - set(found))
    extra = sorted(set(found) - set(expected))
    misshaped = sorted(
        f"{k} {tuple(found[k].shape)} != {tuple(expected[k].shape)}"
        for k in set(found) & set(expected)
        if tuple(found[k].shape) != tuple(expected[k].shape)
    )
    problems = []
    if missing:
        problems.append("missing keys: " + ", ".join(missing))
    if extra:
        problems.append("unexpected keys: " + ", ".join(extra))
    if misshaped:
        problems.append("wrong shapes: " + ", ".join(misshaped))
    if problems:
        raise CheckpointError(f"{what}: " + "; ".join(problems))
    unusable = [
        f"{key} {problem}"
        for key in sorted(expected)
        if (problem := _tensor_problem(found[key], expected[key])) is not None
    ]
    if unusable:
        more = f" (and {len(unusable) - 5} more)" if len(unusable) > 5 else ""
        raise CheckpointError(f"{what}: unusable tensors: " + ", ".join(unusable[:5]) + more)


def _tensor_problem(tensor: torch.Tensor, expected: torch.Tensor) -> str | None:
    """Why a loaded tensor cannot be a weight of the model, or None.

    weights_only loading still lets through sparse, quantised and meta (data-less) tensors
    and any dtype; each would crash or silently corrupt the export further on.
    """
    if tensor.layout != torch.strided:
        return f"is a sparse tensor ({tensor.layout}); expected a dense one"
    if tensor.is_meta:
        return "is a meta tensor (it holds no data)"
    if tensor.is_quantized or tensor.is_complex() or tensor.is_floating_point() != expected.is_floating_point():
        return f"is {tensor.dtype}; expected {expected.dtype}"
    if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
        return "holds non-finite values (NaN or inf)"
    return None


def load_tensor_dict(path: str | os.PathLike, what: str) -> dict:
    """torch.load with weights_only=True, refusing anything that is not a plain mapping."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{what} {path}: no such file")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # the unpickler's many error types all mean the same here
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise CheckpointError(
            f"{what} {path}: not a plain tensor file, refused without running it ({reason[:160]})"
        ) from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{what} {path}: expected a state dict (a mapping), found {type(data).__name__}")
    return data


def _plain_state_dict(data, what: str) -> dict[str, torch.Tensor]:
    if not isinstance(data, dict):
        raise CheckpointError(
            f"{what}: the state dict is a {type(data).__name__}; expected a mapping of names to tensors"
        )
    bad = sorted(str(k) for k, v in data.items() if not isinstance(k, str) or not isinstance(v, torch.Tensor))
    if bad:
        raise CheckpointError(f"{what}: entries that are not tensors: {', '.join(bad[:10])}")
    return dict(data)


def save_checkpoint(checkpoint: Checkpoint, path: str | os.PathLike) -> None:
    """Atomic write: a crash mid-save leaves the previous file intact; only a regular file is replaced."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "state_dict": {k: v.detach().cpu() for k, v in checkpoint.state_dict.items()},
        "mean": [float(v) for v in checkpoint.mean],
        "std": [float(v) for v in checkpoint.std],
        "trained_on": checkpoint.trained_on,
        "extra": checkpoint.extra,
    }
    with replacing(path) as file:
        torch.save(payload, file)


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    data = load_tensor_dict(path, "checkpoint")
    if data.get("format") != FORMAT:
        raise CheckpointError(
            f"checkpoint {path}: not a siwnet checkpoint (format {data.get('format')!r}); "
            "reference .pth files are converted with `siwnet import-reference`"
        )
    try:
        state_dict = _plain_state_dict(data["state_dict"], f"checkpoint {path}")
        mean = tuple(float(v) for v in data["mean"])
        std = tuple(float(v) for v in data["std"])
    except (KeyError, TypeError, ValueError, OverflowError) as error:
        raise CheckpointError(f"checkpoint {path}: malformed entry ({error})") from None
    if len(mean) != 3 or len(std) != 3 or not all(math.isfinite(v) for v in mean + std) or not min(std) > 0:
        raise CheckpointError(
            f"checkpoint {path}: mean/std must be three finite numbers each, std > 0 (found {mean}, {std})"
        )
    checkpoint = Checkpoint(state_dict, mean, std, str(data.get("trained_on", "unknown")), data.get("extra") or {})
    check_state_dict(state_dict, SIWNet().state_dict(), f"checkpoint {path}")
    return checkpoint
