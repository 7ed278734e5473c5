"""A checkpoint back from a float model that `siwnet export` wrote, when the training run is gone.

The export folds each BatchNorm into the convolution before it (the graph keeps a conv
weight and a bias) and reverses the stem's input channels (onnx_export.Network). Both are
undone exactly: the convolution takes the folded weight, its BatchNorm becomes the identity
plus the folded bias (weight 1, running mean 0, running variance 1 - eps), and the stem's
channels are reversed back. The result computes what the model computes, so its sigma head
can be retrained on the same backbone and exported again.
"""

from __future__ import annotations

import os

import onnx
import onnxruntime as ort
import torch
from onnx import numpy_helper

from siwnet.export import ExportError
from siwnet.model_contract import ModelContractError, read_contract, read_normalisation
from siwnet.training.checkpoint import Checkpoint, check_state_dict, load_checkpoint
from siwnet.training.model import SIWNet

PREFIX = "network/model."


def _batch_norm_of(conv: str) -> str:
    """The BatchNorm that follows a convolution in SIWNet's module names."""
    if conv.endswith("downsample.0"):
        return conv[:-1] + "1"
    head, _, last = conv.rpartition(".")
    return (head + "." if head else "") + last.replace("conv", "bn")


def checkpoint_from_onnx(path: str | os.PathLike) -> Checkpoint:
    try:
        proto = onnx.load(str(path))
        contract = read_contract(
            ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"]), str(path)
        )
        mean, std = read_normalisation({p.key: p.value for p in proto.metadata_props}, str(path))
    except ModelContractError as error:
        raise ExportError(str(error)) from None
    except Exception as error:  # onnx and onnxruntime raise many types for a file that is no model
        raise ExportError(
            f"{path}: not an ONNX model ({str(error).splitlines()[0][:160] if str(error) else type(error).__name__})"
        ) from None
    if contract.quantization != "none":
        raise ExportError(f"{path}: an int8 model; take the weights from its float model")
    weights = {
        i.name[len(PREFIX) :]: torch.from_numpy(numpy_helper.to_array(i).copy())
        for i in proto.graph.initializer
        if i.name.startswith(PREFIX)
    }
    model = SIWNet().eval()
    state = {k: v.clone() for k, v in model.state_dict().items()}
    for name, value in weights.items():
        if name.endswith(".weight_bias"):
            bn = _batch_norm_of(name[: -len(".weight_bias")])
            eps = dict(model.named_modules())[bn].eps
            state[f"{bn}.bias"] = value
            state[f"{bn}.weight"] = torch.ones_like(value)
            state[f"{bn}.running_mean"] = torch.zeros_like(value)
            state[f"{bn}.running_var"] = torch.full_like(value, 1.0 - eps)
        elif name in state:
            state[name] = value.flip(1) if name == "conv1.weight" else value
    missing = sorted(
        n
        for n in state
        if not n.endswith("num_batches_tracked") and n.rpartition(".")[0] not in _folded(weights) and n not in weights
    )
    if missing:
        raise ExportError(f"{path}: not a float SIWNet export (no weights for {', '.join(missing[:4])})")
    check_state_dict(state, model.state_dict(), str(path))
    return Checkpoint(state, mean, std, contract.trained_on)


def load_weights(path: str | os.PathLike) -> Checkpoint:
    """A checkpoint file, or the checkpoint read back from a float model (a path ending in .onnx)."""
    return checkpoint_from_onnx(path) if str(path).endswith(".onnx") else load_checkpoint(path)


def _folded(weights: dict) -> set[str]:
    """The BatchNorm modules whose parameters come from a folded convolution bias."""
    return {_batch_norm_of(n[: -len(".weight_bias")]) for n in weights if n.endswith(".weight_bias")}
