"""Where the int8 tracks model's drift comes from: the weights' rounding or the activations', and which tensors.

    python benchmarks/track_int8_sources.py models/siwnet-demo-tracks.onnx ACTIVATION_FRAMES \
        HELD_OUT/labels.csv CAMERA

(the frames of `make demo-tracks-int8`). The network is quantised as `deploy/int8_model.py` does;
then the gate's measurement on the held-out frames of: the int8 model; the same with every
activation's quantise/dequantise pair taken out (the weights' rounding alone); each activation's
pair taken out on its own; and the activations' ranges narrowed per tensor (scale x1.0 ... x0.5,
two greedy sweeps choosing on the activation frames the ratio that lowers the largest p99
|friction diff| of the three outputs), the ranges a fit to the output error would give.
"""

from __future__ import annotations

import sys

import numpy as np
import onnx
from onnx import numpy_helper

from siwnet.calibration.reading import load_calibration
from siwnet.export.activation_frames import load_frames
from siwnet.export.drift import measure_drift, predict
from siwnet.export.pixel_stem import PIXEL_INPUT
from siwnet.export.track_int8 import requantize_tracks_model

FRICTIONS = ("friction", "friction_left", "friction_right")
RATIOS = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5)


def activation_pairs(model: onnx.ModelProto) -> list[onnx.NodeProto]:
    """The QuantizeLinear nodes of activations (weights are stored quantised), the pixel input's excepted:
    its codes are the pixels themselves."""
    return [n for n in model.graph.node if n.op_type == "QuantizeLinear" and n.input[0] != PIXEL_INPUT]


def without_pairs(model: onnx.ModelProto, names: set[str]) -> onnx.ModelProto:
    """model with the quantise/dequantise pairs of these activations (their Q's output names) taken out.

    A pair with the uint8 zero point 0 is also the ReLU the quantiser folded into it, so it becomes
    a Relu; any other an Identity."""
    out = onnx.ModelProto()
    out.CopyFrom(model)
    constants = {t.name: numpy_helper.to_array(t) for t in out.graph.initializer}
    quantisers = {n.output[0]: n for n in out.graph.node if n.op_type == "QuantizeLinear" and n.output[0] in names}
    nodes = []
    for node in out.graph.node:
        if node.output[0] in quantisers:
            continue
        q = quantisers.get(node.input[0]) if node.op_type == "DequantizeLinear" else None
        if q is not None:
            zero = constants[q.input[2]]
            relu = zero.dtype == np.uint8 and int(zero) == 0
            node = onnx.helper.make_node(
                "Relu" if relu else "Identity", [q.input[0]], list(node.output), name=node.name
            )
        nodes.append(node)
    del out.graph.node[:]
    out.graph.node.extend(nodes)
    return out


def with_ranges(model: onnx.ModelProto, ratios: dict[str, float]) -> onnx.ModelProto:
    """model with these activation scales (by initializer name) multiplied by their ratio, zero points kept."""
    out = onnx.ModelProto()
    out.CopyFrom(model)
    for tensor in out.graph.initializer:
        if tensor.name in ratios:
            scaled = numpy_helper.to_array(tensor) * np.float32(ratios[tensor.name])
            tensor.CopyFrom(numpy_helper.from_array(scaled.astype(np.float32), tensor.name))
    return out


def tracks(report) -> str:
    return ", ".join(f"{name} {values['friction']:.4f}" for name, values in report.tracks.items())


def main(argv: list[str]) -> None:
    model_path, activation, held_out, camera = argv
    calibration = load_calibration(camera)
    bevs = load_frames(activation, calibration)[0]
    held, friction, conditions = load_frames(held_out, calibration)
    fp32 = onnx.load(model_path)
    int8 = requantize_tracks_model(fp32, bevs)

    def gate(model) -> str:
        report = measure_drift(fp32, model, held, friction, conditions)
        return f"whole ROI {report.friction_p99:.4f} (bound {report.friction_p99_bound:.4f}), {tracks(report)}"

    pairs = activation_pairs(int8)
    print(f"int8: {gate(int8)}")
    weights_alone = without_pairs(int8, {q.output[0] for q in pairs})
    print(f"weights' rounding alone ({len(pairs)} activation pairs out): {gate(weights_alone)}")
    for q in pairs:
        print(f"- without {q.input[0]}'s rounding: {gate(without_pairs(int8, {q.output[0]}))}", flush=True)

    reference = predict(fp32, bevs)

    def fitting_error(model) -> float:
        outputs = predict(model, bevs)
        return max(float(np.percentile(np.abs(outputs[k] - reference[k]), 99)) for k in FRICTIONS)

    ratios = {q.input[1]: 1.0 for q in pairs}
    best = fitting_error(int8)
    for _ in range(2):
        for scale in ratios:
            for ratio in RATIOS:
                trial = ratios | {scale: ratio}
                error = fitting_error(with_ranges(int8, trial))
                if error < best - 1e-5:
                    best, ratios = error, trial
    narrowed = {k: r for k, r in ratios.items() if r != 1.0}
    print(
        f"ranges fitted on the activation frames ({narrowed}; their largest p99 {best:.4f}): "
        f"{gate(with_ranges(int8, ratios))}"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
