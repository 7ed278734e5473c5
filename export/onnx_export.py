"""Export SIWNet to the ONNX model contract (docs/model-contract.md), checked against PyTorch.

One graph does everything after the warp: uint8 BGR NHWC in, preprocessing, the network,
the sigma scale and the closed-form HDI layer, four float32 outputs. Nothing is written
unless onnxruntime reproduces the PyTorch outputs on a batch of test images.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

from siwnet.export import ExportError
from siwnet.export.graph_chain import chain
from siwnet.export.ir_version import lower_ir_version
from siwnet.export.self_test import stamp_self_test
from siwnet.model_contract import (
    DEFAULT_INTERVAL_LEVEL,
    INPUT_NAME,
    INPUT_SIZE,
    OUTPUT_NAMES,
    contract_metadata,
)
from siwnet.regular_files import replacing
from siwnet.runtime.session import SessionSettings, open_session
from siwnet.training import truncnorm
from siwnet.training.checkpoint import Checkpoint
from siwnet.training.model import SIWNet

OPSET = 18
# The float graph is traced in three parts, chained into one (graph_chain): the int8
# export quantises the middle one only.
NETWORK_INPUT = "x"
NETWORK_OUTPUTS = ("network_friction", "network_sigma")
# Parity bounds between onnxruntime and PyTorch (float32 both).
POINT_TOLERANCE = 1e-5  # friction, sigma
BOUND_TOLERANCE = 2e-5  # lower, upper


class DeployedSIWNet(nn.Module):
    """SIWNet wrapped with the contract's preprocessing and interval layer, written plainly.

    This is the reference the exported graph is checked against; the graph itself is
    traced from Preprocess -> Network -> Interval, which compute the same thing in an
    order that onnxruntime runs faster.
    """

    def __init__(
        self, model: SIWNet, mean, std, interval_level: float = DEFAULT_INTERVAL_LEVEL, sigma_scale: float = 1.0
    ):
        super().__init__()
        self.model = model.eval()
        mean = torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1)
        std = torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1)
        # (pixel / 255 - mean) / std folded into one multiply and one add.
        self.register_buffer("pixel_scale", 1.0 / (255.0 * std))
        self.register_buffer("pixel_offset", -mean / std)
        self.interval_level = float(interval_level)
        self.sigma_scale = float(sigma_scale)

    def forward(self, bev: torch.Tensor):
        rgb = bev.flip(3).permute(0, 3, 1, 2).to(torch.float32)  # BGR NHWC -> RGB NCHW
        x = rgb * self.pixel_scale + self.pixel_offset
        friction, sigma, _ = self.model(x)
        sigma = sigma * self.sigma_scale
        lower, upper = truncnorm.hdi(friction, sigma, self.interval_level)
        return friction, sigma, lower, upper


@dataclass
class ParityReport:
    worst_point: float  # max |difference| of friction and sigma
    worst_bound: float  # max |difference| of lower and upper
    per_output: dict[str, float]

    @property
    def ok(self) -> bool:
        return self.worst_point <= POINT_TOLERANCE and self.worst_bound <= BOUND_TOLERANCE

    def describe(self) -> str:
        parts = ", ".join(f"{name} {diff:.2e}" for name, diff in self.per_output.items())
        return (
            f"max |onnxruntime - pytorch|: {parts} "
            f"(limits: friction/sigma {POINT_TOLERANCE:.0e}, bounds {BOUND_TOLERANCE:.0e})"
        )


def parity_images(count: int = 6, seed: int = 0) -> np.ndarray:
    """Random-noise, smooth and constant-colour BEVs (uint8 BGR NHWC) for the parity check."""
    rng = np.random.default_rng(seed)
    size = (INPUT_SIZE, INPUT_SIZE, 3)
    images = [rng.integers(0, 256, size, dtype=np.uint8) for _ in range(count)]
    ramp = np.linspace(0, 255, INPUT_SIZE, dtype=np.float32)
    images.append(np.stack([np.add.outer(ramp, ramp) / 2] * 3, axis=-1).astype(np.uint8))
    for colour in ((0, 0, 0), (255, 255, 255), (128, 128, 128), (255, 0, 0), (0, 0, 255)):
        images.append(np.broadcast_to(np.array(colour, np.uint8), size).copy())
    return np.stack(images)


@contextlib.contextmanager
def _quiet_exporter():
    """The exporter's progress lines and warnings are noise for a CLI user."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    with warnings.catch_warnings(), open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
        warnings.simplefilter("ignore")
        try:
            yield
        finally:
            logger.setLevel(level)


class Preprocess(nn.Module):
    """uint8 BGR NHWC -> normalised NCHW float, still in BGR order (the network's stem takes BGR).

    Two things keep this cheap in onnxruntime. (1) A channel flip is a reversed slice along
    the input's 3-wide innermost axis, element by element (slow next to the rest of the preprocessing): there is
    none, the stem's weights are reordered instead (Network). (2) For the int8 model,
    onnxruntime runs the convolutions in NHWC and moves the input's NHWC -> NCHW transpose
    down through the elementwise operators, so per-channel constants of shape [1, 3, 1, 1]
    would broadcast over that same axis: they are stored as [1, 3, 1, W], so the broadcast
    runs over whole rows. The arithmetic is DeployedSIWNet's, (pixel * scale + offset) per channel.
    """

    def __init__(self, deployed: DeployedSIWNet):
        super().__init__()
        rows = (1, 1, 1, INPUT_SIZE)
        self.register_buffer("pixel_scale", deployed.pixel_scale.flip(1).repeat(rows).contiguous())
        self.register_buffer("pixel_offset", deployed.pixel_offset.flip(1).repeat(rows).contiguous())

    def forward(self, bev: torch.Tensor) -> torch.Tensor:
        return bev.permute(0, 3, 1, 2).to(torch.float32) * self.pixel_scale + self.pixel_offset


class Network(nn.Module):
    """The bare SIWNet on BGR-ordered input: normalised NCHW float -> f_hat, sigma_hat.

    The stem convolution's input channels are reversed, which is exact (a convolution sums
    over its input channels in any order), so the preprocessing needs no channel flip.
    """

    def __init__(self, model: SIWNet):
        super().__init__()
        self.model = copy.deepcopy(model).eval()
        with torch.no_grad():
            self.model.conv1.weight.copy_(model.conv1.weight.flip(1))

    def forward(self, x: torch.Tensor):
        friction, sigma, _ = self.model(x)
        return friction, sigma


class Interval(nn.Module):
    """f_hat, sigma_hat -> the contract's four outputs: sigma scale and the closed-form HDI."""

    def __init__(self, deployed: DeployedSIWNet):
        super().__init__()
        self.interval_level = deployed.interval_level
        self.sigma_scale = deployed.sigma_scale

    def forward(self, friction: torch.Tensor, sigma: torch.Tensor):
        sigma = sigma * self.sigma_scale
        lower, upper = truncnorm.hdi(friction, sigma, self.interval_level)
        return friction, sigma, lower, upper  # the exporter names pass-through outputs with Identity nodes


def trace(module: nn.Module, examples: tuple[torch.Tensor, ...], input_names, output_names) -> onnx.ModelProto:
    """ONNX graph of a module whose inputs all share the batch dimension N (dynamic)."""
    batch = torch.export.Dim("N", min=1)
    with _quiet_exporter():
        program = torch.onnx.export(
            module.eval(),
            examples,
            input_names=list(input_names),
            output_names=list(output_names),
            dynamic_shapes=tuple({0: batch} for _ in examples),
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            optimize=True,
        )
    proto = program.model_proto
    for value in list(proto.graph.input) + list(proto.graph.output):
        value.type.tensor_type.shape.dim[0].dim_param = "N"
    return proto


def float_parts(checkpoint: Checkpoint, interval_level: float, sigma_scale: float):
    """The three float graphs: preprocessing, network, interval layer."""
    deployed = DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std, interval_level, sigma_scale).eval()
    preprocess = Preprocess(deployed)
    pixels = torch.zeros(2, INPUT_SIZE, INPUT_SIZE, 3, dtype=torch.uint8)
    pre = trace(preprocess, (pixels,), [INPUT_NAME], [NETWORK_INPUT])
    network = trace(
        Network(deployed.model), (torch.zeros(2, 3, INPUT_SIZE, INPUT_SIZE),), [NETWORK_INPUT], NETWORK_OUTPUTS
    )
    post = trace(Interval(deployed), (torch.full((2,), 0.5), torch.full((2,), 0.1)), NETWORK_OUTPUTS, OUTPUT_NAMES)
    return pre, network, post


def contract_model(
    checkpoint: Checkpoint, pre, network, post, interval_level: float, sigma_scale: float, quantization: str
) -> onnx.ModelProto:
    """preprocessing -> network -> interval layer as one contract graph, with its metadata."""
    proto = chain([("preprocess/", pre), ("network/", network), ("interval/", post)])
    onnx.checker.check_model(proto, full_check=True)
    set_metadata(proto, metadata(checkpoint, interval_level, sigma_scale, quantization=quantization))
    return lower_ir_version(proto)


def metadata(checkpoint: Checkpoint, interval_level: float, sigma_scale: float, quantization: str = "none") -> dict:
    return contract_metadata(
        checkpoint.mean,
        checkpoint.std,
        interval_level,
        sigma_scale,
        quantization,
        checkpoint.weights_sha256(),
        checkpoint.trained_on,
    )


def set_metadata(proto: onnx.ModelProto, values: dict) -> None:
    del proto.metadata_props[:]
    for key, value in values.items():
        proto.metadata_props.add(key=key, value=value)


def run_onnx(proto_or_path, bevs: np.ndarray, threads: int = 2) -> dict[str, np.ndarray]:
    """The contract's outputs of a model (proto or file) on a batch of BEVs, on the CPU."""
    model = proto_or_path.SerializeToString() if isinstance(proto_or_path, onnx.ModelProto) else proto_or_path
    session = open_session(model, SessionSettings(intra_op_threads=threads))
    outputs = session.run(list(OUTPUT_NAMES), {INPUT_NAME: bevs})
    return dict(zip(OUTPUT_NAMES, outputs))


def run_torch(module: DeployedSIWNet, bevs: np.ndarray) -> dict[str, np.ndarray]:
    with torch.no_grad():
        outputs = module(torch.from_numpy(bevs))
    return {name: out.numpy() for name, out in zip(OUTPUT_NAMES, outputs)}


def check_parity(proto: onnx.ModelProto, module: DeployedSIWNet, bevs: np.ndarray) -> ParityReport:
    ours = run_onnx(proto, bevs)
    reference = run_torch(module, bevs)
    diffs = {name: float(np.max(np.abs(ours[name] - reference[name]))) for name in OUTPUT_NAMES}
    return ParityReport(
        worst_point=max(diffs["friction"], diffs["sigma"]),
        worst_bound=max(diffs["lower"], diffs["upper"]),
        per_output=diffs,
    )


def build_model(checkpoint: Checkpoint, interval_level: float = DEFAULT_INTERVAL_LEVEL, sigma_scale: float = 1.0):
    """The ONNX model and the PyTorch reference module it must reproduce."""
    if not 0.0 < interval_level < 1.0:
        raise ExportError(f"interval level must be in (0, 1), got {interval_level}")
    if not (sigma_scale > 0.0 and math.isfinite(sigma_scale)):
        raise ExportError(f"sigma scale must be positive and finite, got {sigma_scale}")
    normalisation = tuple(checkpoint.mean) + tuple(checkpoint.std)
    if len(normalisation) != 6 or not all(math.isfinite(v) for v in normalisation) or not min(checkpoint.std) > 0:
        raise ExportError(
            f"mean/std must be three finite numbers each, std > 0 (found {checkpoint.mean}, {checkpoint.std})"
        )
    torch.manual_seed(0)
    module = DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std, interval_level, sigma_scale).eval()
    pre, network, post = float_parts(checkpoint, interval_level, sigma_scale)
    return contract_model(checkpoint, pre, network, post, interval_level, sigma_scale, "none"), module


def save_model(proto: onnx.ModelProto, path: str | os.PathLike) -> None:
    """Atomic write, so that a refused or crashed export leaves no half-written model.

    Only a regular file is replaced: NotARegularFileError (an OSError) for a device or FIFO.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as file:
        onnx.save(lower_ir_version(proto), file)


def export_onnx(
    checkpoint: Checkpoint,
    path: str | os.PathLike,
    interval_level: float = DEFAULT_INTERVAL_LEVEL,
    sigma_scale: float = 1.0,
    parity_bevs: np.ndarray | None = None,
) -> ParityReport:
    """Export, check parity against PyTorch, and write only if it holds."""
    proto, module = build_model(checkpoint, interval_level, sigma_scale)
    bevs = parity_images() if parity_bevs is None else parity_bevs
    report = check_parity(proto, module, bevs)
    if not report.ok:
        raise ExportError(f"onnxruntime disagrees with PyTorch, model not written: {report.describe()}")
    stamp_self_test(proto, proto)
    save_model(proto, path)
    return report
