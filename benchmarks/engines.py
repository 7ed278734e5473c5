"""The engines compare_engines.py times, and how each one turns a camera frame into the four numbers.

EngineSpec names an engine (key, table label, which class runs it, which model file, which modules it
needs); ENGINES lists the built-in ones, engine_specs adds one per --onnx LABEL=MODEL. Each engine class
offers the same four steps, warp, prepare, infer and interval, so that the worker times the model call
and the whole frame the same way for every engine: RuntimeEngine (this project's FrictionEstimator, on
onnxruntime CPU or its OpenVINO plugin), OpenVinoEngine (OpenVINO's own runtime on the ONNX file) and
PyTorchEngine (the reference implementation's way: torch eager, Python preprocessing, scipy interval).
The engines are built inside the worker processes only (make_engine), so each imports its own stack.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL, INTERVAL_LEVEL_KEY, OUTPUT_NAMES, SIGMA_SCALE_KEY

# Threads per engine: every engine, and the sgemm yardstick, runs on the same 2 pinned cores.
THREADS = 2


@dataclass(frozen=True)
class EngineSpec:
    key: str
    label: str
    kind: str  # which worker class runs it
    model: str  # "fp32", "int8" or "checkpoint"
    needs: tuple[str, ...]  # importable modules, else the engine is skipped


ENGINES = (
    EngineSpec(
        "pytorch",
        "(a) PyTorch eager fp32, Python preprocessing, scipy interval",
        "pytorch",
        "checkpoint",
        ("torch", "scipy"),
    ),
    EngineSpec("ort-fp32", "(b) onnxruntime CPU fp32 (siwnet runtime)", "runtime-cpu", "fp32", ()),
    EngineSpec("ort-int8", "(c) onnxruntime CPU int8", "runtime-cpu", "int8", ()),
    EngineSpec(
        "ort-openvino-fp32",
        "(d) onnxruntime + OpenVINO plugin fp32",
        "runtime-openvino",
        "fp32",
        ("onnxruntime_ep_openvino",),
    ),
    EngineSpec(
        "ort-openvino-int8",
        "(d) onnxruntime + OpenVINO plugin int8",
        "runtime-openvino",
        "int8",
        ("onnxruntime_ep_openvino",),
    ),
    EngineSpec("openvino-fp32", "(e) OpenVINO runtime fp32, f32 precision", "openvino-f32", "fp32", ("openvino",)),
    EngineSpec(
        "openvino-fp32-default",
        "(e) OpenVINO runtime fp32, default precision",
        "openvino-default",
        "fp32",
        ("openvino",),
    ),
    EngineSpec("openvino-int8", "(e) OpenVINO runtime int8", "openvino-default", "int8", ("openvino",)),
)
BY_KEY = {spec.key: spec for spec in ENGINES}
# The engine whose results the others are compared with (drift, reduced precision).
BASELINE = "ort-fp32"


class RuntimeEngine:
    """This project's runtime: FrictionEstimator's warp and its contract-checked session."""

    def __init__(self, model: Path, calibration, provider: str, spinning: bool = False):
        from siwnet.runtime.estimator import FrictionEstimator
        from siwnet.runtime.session import SessionSettings

        settings = SessionSettings(intra_op_threads=THREADS, spinning=spinning)
        self.estimator = FrictionEstimator(model, calibration, provider=provider, settings=settings, decode="full")
        quantized = self.estimator.contract.quantization != "none"
        # The OpenVINO plugin picks the float precision itself (bf16 on CPUs with AMX or AVX-512 BF16).
        self.precision = (
            ("int8" if quantized else "fp32")
            if provider == "cpu"
            else ("int8, OpenVINO default" if quantized else "OpenVINO default")
        )

    def warp(self, frame):
        return self.estimator.warp(frame)

    def prepare(self, bev):
        return bev[None]  # preprocessing is inside the graph

    def infer(self, batch):
        return self.estimator.estimate_bevs(batch)

    def interval(self, out):
        return out.friction, out.sigma, out.lower, out.upper  # the interval is inside the graph


class OpenVinoEngine:
    """OpenVINO's own runtime on the ONNX file (preprocessing and interval are in the graph)."""

    def __init__(self, model: Path, calibration, force_f32: bool, quantized: bool):
        import openvino as ov

        from siwnet.calibration.warp import BevWarp

        config = {"INFERENCE_NUM_THREADS": THREADS, "PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1}
        if force_f32:
            config["INFERENCE_PRECISION_HINT"] = "f32"
        compiled = ov.Core().compile_model(str(model), "CPU", config)
        # What OpenVINO runs the float layers in: f32, or bf16/f16 where it picks them itself.
        precision = compiled.get_property("INFERENCE_PRECISION_HINT").get_type_name()
        self.precision = f"int8, {precision}" if quantized else precision
        self.request = compiled.create_infer_request()
        self.outputs = [compiled.output(name) for name in OUTPUT_NAMES]
        self.bev_warp = BevWarp(calibration)

    def warp(self, frame):
        return self.bev_warp.warp(frame)

    def prepare(self, bev):
        return bev[None]

    def infer(self, batch):
        result = self.request.infer({"bev": batch})
        return [result[output] for output in self.outputs]

    def interval(self, out):
        return out


class PyTorchEngine:
    """The reference implementation's way: torch eager, preprocessing in Python, scipy interval."""

    def __init__(self, checkpoint: Path, calibration, fp32_model: Path):
        import onnx
        import torch
        from scipy.stats import truncnorm

        from siwnet.calibration.warp import BevWarp
        from siwnet.export.from_onnx import load_weights

        torch.set_num_threads(THREADS)
        # The interval settings of the fp32 model, so that both paths compute the same numbers.
        metadata = {p.key: p.value for p in onnx.load(str(fp32_model), load_external_data=False).metadata_props}
        self.level = float(metadata.get(INTERVAL_LEVEL_KEY, DEFAULT_INTERVAL_LEVEL))
        self.sigma_scale = float(metadata.get(SIGMA_SCALE_KEY, 1.0))
        self.torch, self.truncnorm = torch, truncnorm
        loaded = load_weights(checkpoint)
        self.model = loaded.model().eval()
        self.mean = torch.tensor(loaded.mean).view(3, 1, 1)
        self.std = torch.tensor(loaded.std).view(3, 1, 1)
        self.bev_warp = BevWarp(calibration)
        self.precision = "fp32"

    def warp(self, frame):
        return self.bev_warp.warp(frame)

    def prepare(self, bev):
        # What ToTensor + Normalize do: RGB, HWC -> CHW, /255, (x - mean) / std.
        rgb = self.torch.from_numpy(np.ascontiguousarray(bev[..., ::-1]))
        x = rgb.permute(2, 0, 1).float().div(255.0)
        return ((x - self.mean) / self.std).unsqueeze(0)

    def infer(self, x):
        with self.torch.inference_mode():
            friction, sigma, _ = self.model(x)
        return float(friction[0]), float(sigma[0])

    def interval(self, out):
        mu, sigma = out
        sigma = max(sigma * self.sigma_scale, 1e-4)
        a, b = (0.0 - mu) / sigma, (1.0 - mu) / sigma
        dist = self.truncnorm(a, b, loc=mu, scale=sigma)
        centre, half = dist.cdf(mu), self.level / 2
        if centre < half:
            lower, upper = 0.0, dist.ppf(self.level)
        elif centre > 1.0 - half:
            lower, upper = dist.ppf(1.0 - self.level), 1.0
        else:
            lower, upper = dist.ppf(centre - half), dist.ppf(centre + half)
        return mu, sigma, float(lower), float(upper)


def engine_specs(args) -> dict[str, EngineSpec]:
    """The built-in engines plus one onnxruntime CPU engine per --onnx LABEL=MODEL."""
    specs = dict(BY_KEY)
    for index, item in enumerate(args.onnx):
        label, _, model = item.partition("=")
        if not label or not model:
            raise SystemExit(f"compare_engines: --onnx {item!r}: expected LABEL=MODEL")
        specs[f"onnx-{index}"] = EngineSpec(f"onnx-{index}", f"{label} (onnxruntime CPU)", "runtime-cpu", model, ())
    return specs


def make_engine(spec: EngineSpec, args):
    from siwnet.calibration.reading import load_calibration

    calibration = load_calibration(args.calib)
    model = Path({"int8": args.int8, "fp32": args.model}.get(spec.model, spec.model))
    if spec.kind == "pytorch":
        return PyTorchEngine(Path(args.checkpoint), calibration, Path(args.model)), calibration
    if spec.kind == "runtime-cpu":
        return RuntimeEngine(model, calibration, "cpu", args.spinning), calibration
    if spec.kind == "runtime-openvino":
        return RuntimeEngine(model, calibration, "openvino", args.spinning), calibration
    return OpenVinoEngine(
        model, calibration, force_f32=spec.kind == "openvino-f32", quantized=spec.model == "int8"
    ), calibration


def missing_module(spec: EngineSpec) -> str | None:
    import importlib.util

    for name in spec.needs:
        if importlib.util.find_spec(name) is None:
            return name
    return None
