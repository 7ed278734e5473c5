"""The per-track model: a float contract model with the track heads attached to its feature map.

The whole-ROI graph is kept node for node and weight for weight; the track heads
(training/track_head.py) are traced on their own and joined to the tensor the whole-ROI
head pools (the last block's output), adding eight outputs and the track metadata. Nothing
is written unless (1) the whole-ROI outputs equal the original model's bit for bit,
(2) onnxruntime reproduces the PyTorch track outputs, and (3) the model passes its own
self-test, whose known answers then cover the track outputs too.
"""

from __future__ import annotations

import os

import numpy as np
import onnx
import torch
from onnx import helper

from siwnet.export import ExportError
from siwnet.export.from_onnx import checkpoint_from_onnx
from siwnet.export.onnx_export import (
    BOUND_TOLERANCE,
    POINT_TOLERANCE,
    DeployedSIWNet,
    parity_images,
    save_model,
    trace,
)
from siwnet.export.self_test import stamp_self_test
from siwnet.model_contract import (
    INPUT_NAME,
    OUTPUT_NAMES,
    QUANTIZATION_KEY,
    TRACK_COLUMNS_KEY,
    TRACK_NAMES,
    TRACK_OUTPUT_NAMES,
    TRACK_SIGMA_SCALE_KEY,
    TRACK_TRAINED_ON_KEY,
    TRACKS_KEY,
)
from siwnet.runtime.session import SessionSettings, open_session
from siwnet.training.checkpoint import Checkpoint
from siwnet.training.track_head import TrackHeads

PREFIX = "tracks/"
COLUMNS_OUTPUT = "feature_columns"  # the cache's extra output: the feature map averaged over its rows


def feature_map_name(proto: onnx.ModelProto) -> str:
    """The tensor the whole-ROI head pools: the input of the ReduceMean feeding the point head's Gemm."""
    produced = {output: node for node in proto.graph.node for output in node.output}
    gemm = next(
        (n for n in proto.graph.node if n.op_type == "Gemm" and any(i.endswith("regressor.0.weight") for i in n.input)),
        None,
    )
    node = produced.get(gemm.input[0]) if gemm is not None else None
    while node is not None and node.op_type in ("Reshape", "Flatten", "Squeeze"):
        node = produced.get(node.input[0])
    if node is None or node.op_type not in ("ReduceMean", "GlobalAveragePool"):
        raise ExportError("not a float SIWNet export: no global pooling before the point head was found")
    return node.input[0]


def with_columns_output(proto: onnx.ModelProto) -> onnx.ModelProto:
    """A copy with one more output, the feature map averaged over its rows [N, 512, W]: what the cache holds."""
    copy = onnx.ModelProto()
    copy.CopyFrom(proto)
    axes = helper.make_tensor(PREFIX + "rows_axis", onnx.TensorProto.INT64, [1], [2])
    copy.graph.initializer.append(axes)
    copy.graph.node.append(
        helper.make_node("ReduceMean", [feature_map_name(proto), axes.name], [COLUMNS_OUTPUT], keepdims=0)
    )
    copy.graph.output.append(helper.make_tensor_value_info(COLUMNS_OUTPUT, onnx.TensorProto.FLOAT, None))
    return copy


def feature_map_shape(proto: onnx.ModelProto, threads: int = 2) -> tuple[int, int]:
    """(channels, width) of the feature map's columns, from one run on a blank BEV."""
    session = open_session(with_columns_output(proto).SerializeToString(), SessionSettings(intra_op_threads=threads))
    side = int(session.get_inputs()[0].shape[1])
    columns = session.run([COLUMNS_OUTPUT], {INPUT_NAME: np.zeros((1, side, side, 3), np.uint8)})[0]
    return int(columns.shape[1]), int(columns.shape[2])


def attach_tracks(
    proto: onnx.ModelProto, heads: TrackHeads, bev_columns: dict[str, tuple[float, float]], trained_on: str
) -> onnx.ModelProto:
    """The model with the track heads' graph joined to its feature map, and the track metadata."""
    name = feature_map_name(proto)
    channels, width = feature_map_shape(proto)
    example = torch.zeros(2, channels, width, width)
    part = trace(heads.eval(), (example,), [name], TRACK_OUTPUT_NAMES)
    model = onnx.ModelProto()
    model.CopyFrom(proto)
    kept = {name, *TRACK_OUTPUT_NAMES}
    for node in part.graph.node:
        copy = onnx.NodeProto()
        copy.CopyFrom(node)
        copy.name = PREFIX + node.name if node.name else ""
        copy.input[:] = [i if not i or i in kept else PREFIX + i for i in node.input]
        copy.output[:] = [o if o in kept else PREFIX + o for o in node.output]
        model.graph.node.append(copy)
    for tensor in part.graph.initializer:
        copy = onnx.TensorProto()
        copy.CopyFrom(tensor)
        copy.name = PREFIX + tensor.name
        model.graph.initializer.append(copy)
    model.graph.output.extend(part.graph.output)
    opsets = {o.domain: o.version for o in model.opset_import}
    for opset in part.opset_import:
        if opset.domain in ("", "ai.onnx") and opset.version > opsets.get(opset.domain, 0):
            raise ExportError(f"the track heads need opset {opset.version}, the model has {opsets.get(opset.domain)}")
    onnx.checker.check_model(model, full_check=True)
    metadata = {p.key: p.value for p in proto.metadata_props}
    if metadata.get(QUANTIZATION_KEY, "none") != "none":
        raise ExportError("the tracks model is built from the float model; give the fp32 file")
    metadata.update(
        {
            TRACKS_KEY: ",".join(TRACK_NAMES),
            TRACK_COLUMNS_KEY: ";".join(f"{bev_columns[t][0]:.4f},{bev_columns[t][1]:.4f}" for t in TRACK_NAMES),
            TRACK_SIGMA_SCALE_KEY: f"{heads.sigma_scale:.8g}",
            TRACK_TRAINED_ON_KEY: trained_on,
        }
    )
    del model.metadata_props[:]
    for key, value in metadata.items():
        model.metadata_props.add(key=key, value=value)
    return model


def check_tracks_model(
    model: onnx.ModelProto, original: onnx.ModelProto, checkpoint: Checkpoint, heads: TrackHeads, bevs: np.ndarray
) -> dict[str, float]:
    """Whole-ROI outputs bit for bit as the original's, track outputs as PyTorch's; ExportError otherwise.
    Returns max |onnxruntime - pytorch| per track output."""
    settings = SessionSettings(intra_op_threads=2)
    ours = open_session(model.SerializeToString(), settings)
    theirs = open_session(original.SerializeToString(), settings)
    names = list(OUTPUT_NAMES) + list(TRACK_OUTPUT_NAMES)
    found = dict(zip(names, ours.run(names, {INPUT_NAME: bevs})))
    before = dict(zip(OUTPUT_NAMES, theirs.run(list(OUTPUT_NAMES), {INPUT_NAME: bevs})))
    for name in OUTPUT_NAMES:
        if not np.array_equal(found[name], before[name]):
            worst = float(np.max(np.abs(found[name] - before[name])))
            raise ExportError(
                f"not written: whole-ROI output {name!r} differs from the original model's by {worst:.3g}"
            )
    deployed = DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std).eval()
    with torch.no_grad():
        rgb = torch.from_numpy(bevs).flip(3).permute(0, 3, 1, 2).to(torch.float32)
        x = rgb * deployed.pixel_scale + deployed.pixel_offset
        model_ = deployed.model
        feature_map = model_.layer4(
            model_.layer3(model_.layer2(model_.layer1(model_.maxpool(model_.relu(model_.bn1(model_.conv1(x)))))))
        )
        reference = dict(zip(TRACK_OUTPUT_NAMES, (v.numpy() for v in heads.eval()(feature_map))))
    differences = {name: float(np.max(np.abs(found[name] - reference[name]))) for name in TRACK_OUTPUT_NAMES}
    for name, difference in differences.items():
        limit = POINT_TOLERANCE if name.startswith(("friction", "sigma")) else BOUND_TOLERANCE
        if not difference <= limit:
            raise ExportError(
                f"not written: onnxruntime's {name} differs from PyTorch's by {difference:.3g} (limit {limit:g})"
            )
    return differences


def export_tracks_model(
    original_path: str | os.PathLike,
    heads: TrackHeads,
    bev_columns: dict[str, tuple[float, float]],
    trained_on: str,
    path: str | os.PathLike,
    parity_bevs: np.ndarray | None = None,
) -> dict[str, float]:
    """Attach, check, stamp the self-test and write atomically; ExportError (nothing written) when refused."""
    original = onnx.load(str(original_path))
    checkpoint = checkpoint_from_onnx(original_path)
    model = attach_tracks(original, heads, bev_columns, trained_on)
    bevs = parity_images() if parity_bevs is None else np.concatenate([parity_images(), parity_bevs])
    differences = check_tracks_model(model, original, checkpoint, heads, bevs)
    stamp_self_test(model, model, parity_bevs, reference_settings=SessionSettings(intra_op_threads=2))
    save_model(model, path)
    return differences
