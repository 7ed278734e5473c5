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

The network takes the picture's own pixel values (siwnet.export.pixel_stem): the
preprocessing's normalisation is folded into the stem convolution, whose padding moves
into the preprocessing, and the network's input is quantised with scale 1, so its codes
are the pixels 0 ... 255, all eight bits and no rounding. The stem's weights are uint8
(U8U8): onnxruntime's x86 kernels then widen both operands to 16 bits and sum pairs in 32
bits, where U8S8 on x86 without VNNI adds pairs of uint8 x int8 products in 16 bits
(VPMADDUBSW), which saturates on a full-range picture and large 7x7 weights. Every other
convolution keeps int8 weights (U8S8, the fast kernels): its input is post-ReLU features,
not a whole picture (benchmarks/README.md, int8 on every CPU). The stem's uint8 weights share
one zero point (onnxruntime 1.15 ... 1.26 refuse a zero point per channel there), chosen for
the weights, each channel's scale and rounding fitted to its output error on the activation
frames and the rounding's mean shift folded into its bias (siwnet.export.stem_fit); the
zero point 128 with plain rounding stays as Recipe(stem_fit="none"). The earlier recipe, the
normalised input on its lower 7 bits, stays as Recipe(pixel_stem=False).

Nothing is written unless the int8 model passes the int8 gate against the fp32 model on
held-out frames (siwnet.export.drift: enough frames of every road state and lighting, and
a bound on the drift for frames it never saw).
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
from siwnet.export.drift import Conditions, DriftReport, check_held_out, measure_drift, stamp_drift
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
from siwnet.export.pixel_stem import PIXEL_INPUT, pixel_network, pixel_preprocessing, stem_padding
from siwnet.export.self_test import stamp_self_test
from siwnet.export.stem_fit import fit_prepared_stem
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
    pixel_stem: bool = True  # the network takes pixel codes, its stem U8U8 (module docstring)
    stem_weights: str = "uint8"  # with pixel_stem and uint8 activations: "uint8" (U8U8) or "int8" (U8S8)
    half_range_input: bool = False  # without pixel_stem: the normalised input on 7 bits (the earlier recipe)
    # uint8 stem weights: 128 the zero point of every channel (True), or one per channel (False: less drift,
    # but onnxruntime before 1.32 refuses a per-channel weight zero point in QLinearConv: "zero point of
    # per-channel filter must be same", measured on 1.15-1.26).
    stem_symmetric: bool = True
    # The pixel stem's weights fitted (siwnet.export.stem_fit): "gptq" (uint8: one zero point chosen for the
    # weights; int8: the zero point 0; each channel's scale and rounding fitted to its output error, bias
    # correction), "nearest" (the same with plain rounding) or "none" (the quantiser's own rounding: uint8
    # under 128, or a zero point per channel without stem_symmetric; int8 symmetric).
    stem_fit: str = "gptq"


def network_inputs(pre: onnx.ModelProto, bevs: np.ndarray, batch: int = ACTIVATION_BATCH):
    """The network's input for each batch of BEVs, computed by the float preprocessing graph itself."""
    session = open_session(pre.SerializeToString(), SessionSettings(intra_op_threads=2))
    for start in range(0, len(bevs), batch):
        yield session.run([NETWORK_INPUT], {INPUT_NAME: np.ascontiguousarray(bevs[start : start + batch])})[0]


def quantize_network(
    network: onnx.ModelProto, pre: onnx.ModelProto, activation_bevs: np.ndarray, recipe: Recipe = Recipe()
) -> tuple[onnx.ModelProto, onnx.ModelProto]:
    """(preprocessing, network quantised to QDQ int8) with activation ranges from the activation frames' BEVs.

    With recipe.pixel_stem the preprocessing is the pixel one (siwnet.export.pixel_stem), else `pre` itself."""
    methods = {
        "entropy": CalibrationMethod.Entropy,
        "minmax": CalibrationMethod.MinMax,
        "percentile": CalibrationMethod.Percentile,
    }
    activations = {"uint8": QuantType.QUInt8, "int8": QuantType.QInt8}
    if (
        recipe.ranges not in methods
        or recipe.activations not in activations
        or recipe.stem_weights not in activations
        or recipe.stem_fit not in ("gptq", "nearest", "none")
    ):
        raise ValueError(f"unknown quantisation recipe {recipe}")
    if recipe.pixel_stem:
        pre, network = pixel_preprocessing(pre, stem_padding(network)), pixel_network(network, pre)

    # The histogram calibrators (entropy, percentile) need equal batches and keep all activations.
    batch = ACTIVATION_BATCH if recipe.ranges == "minmax" else 1

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.batches = network_inputs(pre, activation_bevs, batch)

        def get_next(self):
            x = next(self.batches, None)
            return None if x is None else {NETWORK_INPUT: x}

    with tempfile.TemporaryDirectory(prefix="siwnet-int8-") as folder:
        folder = Path(folder)
        onnx.save(network, folder / "network.onnx")
        quant_pre_process(str(folder / "network.onnx"), str(folder / "prepared.onnx"))
        prepared = onnx.load(str(folder / "prepared.onnx"))
        overrides = input_overrides(pre, prepared, recipe)
        if recipe.pixel_stem and recipe.stem_fit != "none":
            stem = next(n for n in prepared.graph.node if n.op_type == "Conv" and n.input[0] == PIXEL_INPUT)
            signed = not (recipe.activations == "uint8" and recipe.stem_weights == "uint8")  # int8 stem weights
            overrides[stem.input[1]] = fit_prepared_stem(
                prepared, stem, network_inputs(pre, activation_bevs), recipe.stem_fit, signed
            )
            onnx.save(prepared, folder / "prepared.onnx")
        # The calibrator prints its progress on stdout, which is the CLI's report channel.
        with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
            quantize_static(
                str(folder / "prepared.onnx"),
                str(folder / "int8.onnx"),
                Reader(),
                quant_format=QuantFormat.QDQ,
                per_channel=True,
                activation_type=activations[recipe.activations],
                weight_type=QuantType.QInt8,
                op_types_to_quantize=list(recipe.op_types),
                calibrate_method=methods[recipe.ranges],
                calibration_providers=["CPUExecutionProvider"],
                extra_options={"TensorQuantOverrides": overrides},
            )
        return pre, onnx.load(str(folder / "int8.onnx"))


def input_overrides(pre: onnx.ModelProto, prepared: onnx.ModelProto, recipe: Recipe) -> dict:
    """onnxruntime's TensorQuantOverrides for the network's input and the stem's weights.

    Pixel stem: the input with scale 1 and the zero point of pixel 0, so its codes are the
    pixel values; the stem's weights uint8 per output channel, each channel with its own
    scale and the zero point 128 (Recipe.stem_symmetric: what every onnxruntime release opens;
    a zero point per channel runs only on the newest: benchmarks/README.md). With Recipe.stem_fit
    the stem's scales and zero point are the fit's instead (quantize_network)."""
    if not recipe.pixel_stem:
        return {NETWORK_INPUT: [half_range(pre)]} if recipe.half_range_input else {}
    zero_point = {"uint8": np.array(0, np.uint8), "int8": np.array(-128, np.int8)}[recipe.activations]
    overrides: dict = {PIXEL_INPUT: [{"scale": np.array(1.0, np.float32), "zero_point": zero_point}]}
    if recipe.activations == "uint8" and recipe.stem_weights == "uint8":
        stem = next(n for n in prepared.graph.node if n.op_type == "Conv" and n.input[0] == PIXEL_INPUT)
        channels = next(t.dims[0] for t in prepared.graph.initializer if t.name == stem.input[1])
        overrides[stem.input[1]] = [
            {"quant_type": QuantType.QUInt8, "symmetric": recipe.stem_symmetric, "axis": 0} for _ in range(channels)
        ]
    return overrides


def half_range(pre: onnx.ModelProto) -> dict:
    """The quantisation range of the network's input that maps every possible input onto the
    lower 128 codes: from the preprocessing of a black and a white BEV (the extremes of its
    per-channel affine map), with the span stretched by 255 / 127."""
    side = pre.graph.input[0].type.tensor_type.shape.dim[1].dim_value
    extremes = np.stack([np.zeros((side, side, 3), np.uint8), np.full((side, side, 3), 255, np.uint8)])
    x = next(network_inputs(pre, extremes))
    low, high = min(float(x.min()), 0.0), max(float(x.max()), 0.0)
    return {"rmin": np.float32(low), "rmax": np.float32(low + (high - low) * 255 / 127)}


def build_int8_models(
    checkpoint: Checkpoint,
    activation_bevs: np.ndarray,
    interval_level: float = DEFAULT_INTERVAL_LEVEL,
    sigma_scale: float = 1.0,
    recipe: Recipe = Recipe(),
) -> tuple[onnx.ModelProto, onnx.ModelProto]:
    """(fp32, int8) contract models that differ only in the network: float or quantised.

    The fp32 one is the graph `siwnet export` writes (built by the same float_parts and
    contract_model; tests/export/test_quantize.py checks it), so the drift measured between the
    two is the quantisation's alone.
    """
    if len(activation_bevs) == 0:
        raise ExportError("no activation frames")
    pre, network, post = float_parts(checkpoint, interval_level, sigma_scale)
    int8_pre, quantised = quantize_network(network, pre, activation_bevs, recipe)
    fp32 = contract_model(checkpoint, pre, network, post, interval_level, sigma_scale, "none")
    int8 = contract_model(
        checkpoint,
        int8_pre,
        quantised,
        post,
        interval_level,
        sigma_scale,
        QUANTIZATION_BY_ACTIVATIONS[recipe.activations],
    )
    return fp32, int8


def requantize_contract_model(
    fp32: onnx.ModelProto, activation_bevs: np.ndarray, recipe: Recipe = Recipe()
) -> onnx.ModelProto:
    """The int8 model of an fp32 contract model written by `siwnet export`, without its checkpoint.

    The contract graph is cut at the tensors that link its three parts (the network's input
    and outputs keep their names through the chaining), the network is quantised as
    build_int8_models does, and the parts are chained again under the fp32 model's metadata.
    For a model whose checkpoint is not at hand, such as the bundled one; the int8 gate is
    pass_gate's (deploy/int8_model.py runs it).
    """
    # Picture-quality bands carry over (the int8 gate holds the outputs to the fp32 ones); `siwnet
    # picture-bands` refits them on the int8 model's own outputs.
    metadata = {p.key: p.value for p in fp32.metadata_props}
    if metadata.get(QUANTIZATION_KEY) != "none":
        raise ExportError(
            f"not an fp32 SIWNet model ({QUANTIZATION_KEY} "
            f"{metadata.get(QUANTIZATION_KEY, 'missing')}): give the fp32 export"
        )
    if len(activation_bevs) == 0:
        raise ExportError("no activation frames")
    extractor = onnx.utils.Extractor(onnx.shape_inference.infer_shapes(fp32))
    pre = extractor.extract_model([INPUT_NAME], [NETWORK_INPUT])
    network = extractor.extract_model([NETWORK_INPUT], list(NETWORK_OUTPUTS))
    post = extractor.extract_model(list(NETWORK_OUTPUTS), list(OUTPUT_NAMES))
    int8_pre, quantised = quantize_network(network, pre, activation_bevs, recipe)
    int8 = chain([("preprocess/", int8_pre), ("network/", quantised), ("interval/", post)])
    onnx.checker.check_model(int8, full_check=True)
    set_metadata(int8, metadata | {QUANTIZATION_KEY: QUANTIZATION_BY_ACTIVATIONS[recipe.activations]})
    stamp_self_test(int8, fp32, activation_bevs)
    return lower_ir_version(int8)


def pass_gate(
    int8: onnx.ModelProto,
    fp32: onnx.ModelProto,
    activation_bevs: np.ndarray,
    holdout_bevs: np.ndarray,
    holdout_friction: np.ndarray | None,
    conditions: Conditions | None,
) -> DriftReport:
    """The int8 gate (siwnet.export.drift) for an int8 model of `fp32`; its figures and the self-test
    stamped into `int8` when it passes, ExportError (HeldOutFramesError for too little evidence) when not."""
    report = measure_drift(fp32, int8, holdout_bevs, holdout_friction, conditions)
    if not report.ok:
        quantization = {p.key: p.value for p in int8.metadata_props}.get(QUANTIZATION_KEY)
        kind = "S8S8 " if quantization == QUANTIZATION_BY_ACTIVATIONS["int8"] else ""
        raise ExportError(f"{kind}int8 model drifts from fp32, not written: {report.describe()}")
    stamp_drift(int8, report)
    stamp_self_test(int8, fp32, activation_bevs)
    return report


def export_int8(
    checkpoint: Checkpoint,
    path: str | os.PathLike,
    activation_bevs: np.ndarray,
    holdout_bevs: np.ndarray,
    holdout_friction: np.ndarray | None = None,
    interval_level: float = DEFAULT_INTERVAL_LEVEL,
    sigma_scale: float = 1.0,
    activations: str = "uint8",
    holdout_conditions: Conditions | None = None,
) -> DriftReport:
    """Quantise, hold the model to the int8 gate against the fp32 model on held-out BEVs, write only if it passes.

    holdout_friction: the labels of the held-out frames, for the MAE check (None: skipped).
    holdout_conditions: the road state and lighting of each held-out frame (the gate refuses without).
    activations: "uint8" (U8S8) or "int8" (S8S8); both are held to the same gate.
    """
    if activations not in QUANTIZATION_BY_ACTIVATIONS:
        raise ExportError(f"unknown activation type {activations!r}: use uint8 or int8")
    check_held_out(len(holdout_bevs), holdout_conditions)  # before minutes of quantisation
    fp32, int8 = build_int8_models(
        checkpoint, activation_bevs, interval_level, sigma_scale, Recipe(activations=activations)
    )
    report = pass_gate(int8, fp32, activation_bevs, holdout_bevs, holdout_friction, holdout_conditions)
    save_model(int8, path)
    return report
