"""Export SIWNet to the ONNX model contract (README: Export to ONNX), checked against PyTorch.

One graph does everything after the warp: uint8 BGR NHWC in, preprocessing, the network,
the sigma scale and the closed-form HDI layer, four float32 outputs. Nothing is written
unless onnxruntime reproduces the PyTorch outputs on a batch of test images.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

from siwnet.export import truncnorm
from siwnet.export.checkpoint import Checkpoint
from siwnet.export.model import SIWNet

FORMAT_VERSION = "1"
OPSET = 18
INPUT_SIZE = 324
INPUT_NAME = "bev"
OUTPUT_NAMES = ("friction", "sigma", "lower", "upper")
GRIP_RANGE = (0.09, 0.82)
# Parity bounds between onnxruntime and PyTorch (float32 both).
POINT_TOLERANCE = 1e-5  # friction, sigma
BOUND_TOLERANCE = 2e-5  # lower, upper


class ExportError(RuntimeError):
    """The export was refused; str() says why, with figures."""


class DeployedSIWNet(nn.Module):
    """SIWNet wrapped with the contract's preprocessing and interval layer."""

    def __init__(self, model: SIWNet, mean, std, interval_level: float = 0.9, sigma_scale: float = 1.0):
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


def trace_to_onnx(module: nn.Module) -> onnx.ModelProto:
    example = torch.from_numpy(parity_images(2)[:2])
    batch = torch.export.Dim("N", min=1)
    with _quiet_exporter():
        program = torch.onnx.export(
            module,
            (example,),
            input_names=[INPUT_NAME],
            output_names=list(OUTPUT_NAMES),
            dynamic_shapes=({0: batch},),
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            optimize=True,
        )
    proto = program.model_proto
    # The exporter names the batch dimension itself; the contract calls it N everywhere.
    for value in list(proto.graph.input) + list(proto.graph.output):
        dim = value.type.tensor_type.shape.dim[0]
        dim.dim_param = "N"
    return proto


def metadata(checkpoint: Checkpoint, interval_level: float, sigma_scale: float, quantization: str = "none") -> dict:
    return {
        "siwnet.format": FORMAT_VERSION,
        "siwnet.input_size": str(INPUT_SIZE),
        "siwnet.channel_order": "BGR",
        "siwnet.mean": ",".join(f"{v:.8g}" for v in checkpoint.mean),
        "siwnet.std": ",".join(f"{v:.8g}" for v in checkpoint.std),
        "siwnet.interval_level": f"{interval_level:g}",
        "siwnet.sigma_scale": f"{sigma_scale:.8g}",
        "siwnet.grip_range": ",".join(f"{v:g}" for v in GRIP_RANGE),
        "siwnet.quantization": quantization,
        "siwnet.weights_sha256": checkpoint.weights_sha256(),
        "siwnet.trained_on": checkpoint.trained_on,
    }


def set_metadata(proto: onnx.ModelProto, values: dict) -> None:
    del proto.metadata_props[:]
    for key, value in values.items():
        proto.metadata_props.add(key=key, value=value)


def run_onnx(proto_or_path, bevs: np.ndarray, threads: int = 2) -> dict[str, np.ndarray]:
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    model = proto_or_path.SerializeToString() if isinstance(proto_or_path, onnx.ModelProto) else str(proto_or_path)
    session = ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])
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


def build_model(checkpoint: Checkpoint, interval_level: float = 0.9, sigma_scale: float = 1.0):
    """The ONNX model and the PyTorch module it was traced from."""
    if not 0.0 < interval_level < 1.0:
        raise ExportError(f"interval level must be in (0, 1), got {interval_level}")
    if not sigma_scale > 0.0:
        raise ExportError(f"sigma scale must be positive, got {sigma_scale}")
    torch.manual_seed(0)
    module = DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std, interval_level, sigma_scale).eval()
    proto = trace_to_onnx(module)
    onnx.checker.check_model(proto, full_check=True)
    set_metadata(proto, metadata(checkpoint, interval_level, sigma_scale))
    return proto, module


def save_model(proto: onnx.ModelProto, path: str | os.PathLike) -> None:
    """Atomic write, so that a refused or crashed export leaves no half-written model."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    os.close(fd)
    try:
        onnx.save(proto, tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; a model file is meant to be shared
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def export_onnx(
    checkpoint: Checkpoint,
    path: str | os.PathLike,
    interval_level: float = 0.9,
    sigma_scale: float = 1.0,
    parity_bevs: np.ndarray | None = None,
) -> ParityReport:
    """Export, check parity against PyTorch, and write only if it holds."""
    proto, module = build_model(checkpoint, interval_level, sigma_scale)
    bevs = parity_images() if parity_bevs is None else parity_bevs
    report = check_parity(proto, module, bevs)
    if not report.ok:
        raise ExportError(f"onnxruntime disagrees with PyTorch, model not written: {report.describe()}")
    save_model(proto, path)
    return report
