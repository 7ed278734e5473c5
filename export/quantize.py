"""Static INT8 export: the backbone quantised, preprocessing and the interval layer in float.

The network (normalised NCHW float in, f_hat and sigma_hat out) is exported as a graph of
its own and quantised with onnxruntime's static quantisation: QDQ format, per-channel
int8 weights, uint8 activations (U8S8, the x86 kernels' kind) or int8 activations (S8S8,
what Arm cores with dot-product instructions run natively) with min/max ranges from BEVs
made by the run-time warp, after onnxruntime's `quant_pre_process` (shape inference, BN folding).
Only the backbone's operators are quantised; the two small heads stay float. The
contract graph is then chained together: float preprocessing -> quantised network ->
float sigma scale and HDI layer. Quantising the whole contract graph instead puts the
uint8 -> float preprocessing and the interval arithmetic through quantise/dequantise
pairs, which makes the model slower than fp32 and its bounds coarse.

The network's input is quantised onto the lower half of the 8-bit range (0 ... 127 as
uint8; -128 ... -1 as int8, which x86 kernels shift to the same uint8 values). On x86
without VNNI, onnxruntime's int8 convolutions add pairs of uint8 x int8 products in 16
bits (VPMADDUBSW), which saturates above 32767. The stem convolution is where that
happens: its input is the whole normalised picture, spread over the full range, and its
7x7 weights are large. With 7-bit input values a pair is at most 2 x 127 x 127 = 32258,
so every CPU computes the arithmetic the QDQ graph defines; the price is one bit of the
input's resolution (benchmarks/README.md, int8 on every CPU).

Nothing is written unless the int8 model stays within the drift limits of the fp32
model on held-out frames (siwnet.export.drift).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import onnx.utils
from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType, quantize_static
from onnxruntime.quantization.shape_inference import quant_pre_process

from siwnet.export import ExportError
from siwnet.export.drift import DriftReport, measure_drift
from siwnet.export.graph_chain import chain
from siwnet.export.ir_version import lower_ir_version
from siwnet.export.onnx_export import (
    NETWORK_INPUT,
    NETWORK_OUTPUTS,
    contract_model,
    float_parts,
    save_model,
    set_metadata,
)
from siwnet.export.self_test import stamp_self_test
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL, INPUT_NAME, OUTPUT_NAMES, QUANTIZATION_KEY
from siwnet.runtime.session import SessionSettings, open_session
from siwnet.training.checkpoint import Checkpoint

QUANTIZATION = "int8-qdq"
# `siwnet.quantization` of the model for each activation type. The U8S8 value keeps the name
# models have carried since before S8S8 existed, so that those models read the same.
QUANTIZATION_BY_ACTIVATIONS = {"uint8": QUANTIZATION, "int8": "int8-qdq-s8s8"}
# The backbone's operators: the heads after the global pool (a few hundred thousand
# multiply-accumulates of 2 G) stay float, so friction and sigma are not rounded to
# 8 bits on their way out.
QUANTIZED_OPS = ("Conv", "Relu", "Add", "MaxPool")
# onnxruntime's min/max calibrator keeps two numbers per tensor and batch, so memory is no concern.
# (Its CalibMaxIntermediateOutputs option is not used: in onnxruntime 1.32 it discards the
# collected batches at each flush without merging their ranges, so the ranges come from the
# last few batches only, and a frame count divisible by it fails with "No data is collected".)
ACTIVATION_BATCH = 8


@dataclass(frozen=True)
class Recipe:
    """How the network is quantised. The defaults are what `siwnet export --quantize` does;
    benchmarks/int8_variants.py measures the alternatives (drift and speed)."""

    ranges: str = "minmax"  # activation ranges: "minmax", "entropy" or "percentile"
    op_types: tuple[str, ...] = QUANTIZED_OPS
    activations: str = "uint8"  # "uint8" (U8S8 kernels with the int8 weights) or "int8" (S8S8)
    half_range_input: bool = True  # the network's input on 7 bits, so no CPU saturates (module docstring)


def network_inputs(pre: onnx.ModelProto, bevs: np.ndarray, batch: int = ACTIVATION_BATCH):
    """The network's input for each batch of BEVs, computed by the float preprocessing graph itself."""
    session = open_session(pre.SerializeToString(), SessionSettings(intra_op_threads=2))
    for start in range(0, len(bevs), batch):
        yield session.run([NETWORK_INPUT], {INPUT_NAME: np.ascontiguousarray(bevs[start:start + batch])})[0]


def quantize_network(network: onnx.ModelProto, pre: onnx.ModelProto, activation_bevs: np.ndarray,
                     recipe: Recipe = Recipe()) -> onnx.ModelProto:
    """The network quantised to QDQ int8 with activation ranges from the activation frames' BEVs."""
    methods = {"entropy": CalibrationMethod.Entropy, "minmax": CalibrationMethod.MinMax,
               "percentile": CalibrationMethod.Percentile}
    activations = {"uint8": QuantType.QUInt8, "int8": QuantType.QInt8}
    if recipe.ranges not in methods or recipe.activations not in activations:
        raise ValueError(f"unknown quantisation recipe {recipe}")

    # The histogram calibrators (entropy, percentile) need equal batches and keep all activations.
    batch = ACTIVATION_BATCH if recipe.ranges == "minmax" else 1

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.batches = network_inputs(pre, activation_bevs, batch)

        def get_next(self):
            x = next(self.batches, None)
            return None if x is None else {NETWORK_INPUT: x}

    overrides = {NETWORK_INPUT: [half_range(pre)]} if recipe.half_range_input else {}
    with tempfile.TemporaryDirectory(prefix="siwnet-int8-") as folder:
        folder = Path(folder)
        onnx.save(network, folder / "network.onnx")
        quant_pre_process(str(folder / "network.onnx"), str(folder / "prepared.onnx"))
        # The calibrator prints its progress on stdout, which is the CLI's report channel.
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
            quantize_static(
                str(folder / "prepared.onnx"), str(folder / "int8.onnx"), Reader(),
                quant_format=QuantFormat.QDQ, per_channel=True,
                activation_type=activations[recipe.activations], weight_type=QuantType.QInt8,
                op_types_to_quantize=list(recipe.op_types),
                calibrate_method=methods[recipe.ranges],
                calibration_providers=["CPUExecutionProvider"],
                extra_options={"TensorQuantOverrides": overrides},
            )
        return onnx.load(str(folder / "int8.onnx"))


def half_range(pre: onnx.ModelProto) -> dict:
    """The quantisation range of the network's input that maps every possible input onto the
    lower 128 codes: from the preprocessing of a black and a white BEV (the extremes of its
    per-channel affine map), with the span stretched by 255 / 127."""
    side = pre.graph.input[0].type.tensor_type.shape.dim[1].dim_value
    extremes = np.stack([np.zeros((side, side, 3), np.uint8), np.full((side, side, 3), 255, np.uint8)])
    x = next(network_inputs(pre, extremes))
    low, high = min(float(x.min()), 0.0), max(float(x.max()), 0.0)
    return {"rmin": np.float32(low), "rmax": np.float32(low + (high - low) * 255 / 127)}


def build_int8_models(checkpoint: Checkpoint, activation_bevs: np.ndarray,
                      interval_level: float = DEFAULT_INTERVAL_LEVEL, sigma_scale: float = 1.0,
                      recipe: Recipe = Recipe()) -> tuple[onnx.ModelProto, onnx.ModelProto]:
    """(fp32, int8) contract models that differ only in the network: float or quantised.

    The fp32 one is the graph `siwnet export` writes (built by the same float_parts and
    contract_model; tests/export/test_quantize.py checks it), so the drift measured between the
    two is the quantisation's alone.
    """
    if len(activation_bevs) == 0:
        raise ExportError("no activation frames")
    pre, network, post = float_parts(checkpoint, interval_level, sigma_scale)
    quantised = quantize_network(network, pre, activation_bevs, recipe)
    fp32 = contract_model(checkpoint, pre, network, post, interval_level, sigma_scale, "none")
    int8 = contract_model(checkpoint, pre, quantised, post, interval_level, sigma_scale,
                          QUANTIZATION_BY_ACTIVATIONS[recipe.activations])
    return fp32, int8


def requantize_contract_model(fp32: onnx.ModelProto, activation_bevs: np.ndarray,
                              recipe: Recipe = Recipe()) -> onnx.ModelProto:
    """The int8 model of an fp32 contract model written by `siwnet export`, without its checkpoint.

    The contract graph is cut at the tensors that link its three parts (the network's input
    and outputs keep their names through the chaining), the network is quantised as
    build_int8_models does, and the parts are chained again under the fp32 model's metadata.
    For a model whose checkpoint is not at hand, such as the bundled one; no drift check.
    """
    metadata = {p.key: p.value for p in fp32.metadata_props}
    if metadata.get(QUANTIZATION_KEY) != "none":
        raise ExportError(f"not an fp32 SIWNet model ({QUANTIZATION_KEY} "
                          f"{metadata.get(QUANTIZATION_KEY, 'missing')}): give the fp32 export")
    if len(activation_bevs) == 0:
        raise ExportError("no activation frames")
    extractor = onnx.utils.Extractor(onnx.shape_inference.infer_shapes(fp32))
    pre = extractor.extract_model([INPUT_NAME], [NETWORK_INPUT])
    network = extractor.extract_model([NETWORK_INPUT], list(NETWORK_OUTPUTS))
    post = extractor.extract_model(list(NETWORK_OUTPUTS), list(OUTPUT_NAMES))
    quantised = quantize_network(network, pre, activation_bevs, recipe)
    int8 = chain([("preprocess/", pre), ("network/", quantised), ("interval/", post)])
    onnx.checker.check_model(int8, full_check=True)
    set_metadata(int8, metadata | {QUANTIZATION_KEY: QUANTIZATION_BY_ACTIVATIONS[recipe.activations]})
    stamp_self_test(int8, fp32, activation_bevs)
    return lower_ir_version(int8)


def export_int8(
    checkpoint: Checkpoint,
    path: str | os.PathLike,
    activation_bevs: np.ndarray,
    holdout_bevs: np.ndarray,
    holdout_friction: np.ndarray | None = None,
    interval_level: float = DEFAULT_INTERVAL_LEVEL,
    sigma_scale: float = 1.0,
    activations: str = "uint8",
) -> DriftReport:
    """Quantise, measure the drift against the fp32 model on held-out BEVs, write only if it holds.

    holdout_friction: the labels of the held-out frames, for the MAE check (None: skipped).
    activations: "uint8" (U8S8) or "int8" (S8S8); both are held to the same drift limits.
    """
    if activations not in QUANTIZATION_BY_ACTIVATIONS:
        raise ExportError(f"unknown activation type {activations!r}: use uint8 or int8")
    if len(holdout_bevs) == 0:
        raise ExportError("no held-out frames to measure the drift on")
    fp32, int8 = build_int8_models(checkpoint, activation_bevs, interval_level, sigma_scale,
                                   Recipe(activations=activations))
    report = measure_drift(fp32, int8, holdout_bevs, holdout_friction)
    if not report.ok:
        kind = "S8S8 " if activations == "int8" else ""
        raise ExportError(f"{kind}int8 model drifts from fp32, not written: {report.describe()}")
    stamp_self_test(int8, fp32, activation_bevs)
    save_model(int8, path)
    return report
