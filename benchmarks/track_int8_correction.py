"""Is the int8 tracks model's drift a bias of its feature map that a correction before the track heads removes?

    python benchmarks/track_int8_correction.py models/siwnet-demo-tracks.onnx ACTIVATION_FRAMES \
        HELD_OUT/labels.csv CAMERA

(the frames of `make demo-tracks-int8`). The network is quantised as `deploy/int8_model.py` does;
the fp32 and int8 feature maps (the tensor both heads pool) are compared on the activation
frames, and three corrections fitted there are put between the int8 feature map and the track
heads: the mean difference per channel, per channel and position, and a least-squares scale
and offset per channel. Each model goes through the int8 gate's measurement on the held-out frames.
"""

from __future__ import annotations

import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

from siwnet.calibration.reading import load_calibration
from siwnet.export.activation_frames import load_frames
from siwnet.export.drift import measure_drift
from siwnet.export.track_int8 import requantize_tracks_model
from siwnet.export.track_model import feature_map_name
from siwnet.model_contract import INPUT_NAME


def feature_maps(model: onnx.ModelProto, name: str, bevs: np.ndarray) -> np.ndarray:
    probe = onnx.ModelProto()
    probe.CopyFrom(model)
    probe.graph.output.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, None))
    session = ort.InferenceSession(probe.SerializeToString(), providers=["CPUExecutionProvider"])
    return np.concatenate([session.run([name], {INPUT_NAME: bevs[i : i + 16]})[0] for i in range(0, len(bevs), 16)])


def corrected(int8: onnx.ModelProto, name: str, scale: np.ndarray, offset: np.ndarray) -> onnx.ModelProto:
    """int8 with the track heads reading name * scale + offset (the whole-ROI head untouched)."""
    model = onnx.ModelProto()
    model.CopyFrom(int8)
    fixed = f"{name}/corrected"
    for node in model.graph.node:
        if node.name.startswith("heads/"):  # the track heads' part of the chained int8 model
            node.input[:] = [fixed if i == name else i for i in node.input]
    model.graph.initializer.extend(
        [
            numpy_helper.from_array(scale.astype(np.float32), f"{name}/scale"),
            numpy_helper.from_array(offset.astype(np.float32), f"{name}/offset"),
        ]
    )
    nodes = list(model.graph.node)
    at = next(k for k, node in enumerate(nodes) if name in node.output) + 1
    nodes[at:at] = [
        helper.make_node("Mul", [name, f"{name}/scale"], [f"{name}/scaled"], name="heads/correction/mul"),
        helper.make_node("Add", [f"{name}/scaled", f"{name}/offset"], [fixed], name="heads/correction/add"),
    ]
    del model.graph.node[:]
    model.graph.node.extend(nodes)
    return model


def main(argv: list[str]) -> None:
    model_path, activation, held_out, camera = argv
    calibration = load_calibration(camera)
    bevs = load_frames(activation, calibration)[0]
    held, friction, conditions = load_frames(held_out, calibration)
    fp32 = onnx.load(model_path)
    name = feature_map_name(fp32)
    int8 = requantize_tracks_model(fp32, bevs)
    f32, i8 = (feature_maps(m, name, bevs).astype(np.float64) for m in (fp32, int8))
    difference = f32 - i8
    print(
        f"feature map {f32.shape[1:]}: mean |fp32 - int8| {np.abs(difference).mean():.4f}, of which the mean per "
        f"channel {np.abs(difference.mean(axis=(0, 2, 3))).mean():.4f}, per channel and position "
        f"{np.abs(difference.mean(axis=0)).mean():.4f}"
    )
    channels = f32.shape[1]
    x = i8.transpose(1, 0, 2, 3).reshape(channels, -1)
    y = f32.transpose(1, 0, 2, 3).reshape(channels, -1)
    slope = np.mean((x - x.mean(1, keepdims=True)) * (y - y.mean(1, keepdims=True)), 1) / np.maximum(x.var(1), 1e-12)
    ones = np.ones((1, channels, 1, 1))
    variants = {
        "none": (ones, 0 * ones),
        "offset per channel": (ones, difference.mean(axis=(0, 2, 3))[None, :, None, None]),
        "offset per channel and position": (ones, difference.mean(axis=0)[None]),
        "scale and offset per channel": (
            slope[None, :, None, None],
            (y.mean(1) - slope * x.mean(1))[None, :, None, None],
        ),
    }
    for label, (scale, offset) in variants.items():
        report = measure_drift(fp32, corrected(int8, name, scale, offset), held, friction, conditions)
        print(f"- {label}: {report.describe()}")


if __name__ == "__main__":
    main(sys.argv[1:])
