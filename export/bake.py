"""`siwnet bake`: a contract model and a camera calibration -> one ONNX file, camera frame in, friction out.

The baked graph is the camera's BEV warp (bev_gather's tables as initializers: one Gather
on the flattened frame, the fixed-point sums in float, which are exact for these integer
ranges) followed by the model's own graph, unchanged. Any onnxruntime binding (C, C++,
Java, C#, JavaScript, Rust) then runs the whole pipeline from the camera's pixels. Needs
the onnx package (the [bake] extra), not torch.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from siwnet.calibration.calibration import DECODE_REDUCTIONS, CalibrationError
from siwnet.calibration.reading import calibration_from_text
from siwnet.export import ExportError
from siwnet.export.bev_gather import REMAP_BITS, BevGather, bev_gather
from siwnet.export.graph_chain import chain
from siwnet.export.self_test import stamp_self_test
from siwnet.model_contract import (
    CALIBRATION_KEY,
    CALIBRATION_SHA256_KEY,
    FRAME_INPUT_NAME,
    FRAME_SCALE_KEY,
    FRAME_SIZE_KEY,
    INPUT_KEY,
    INPUT_NAME,
    INPUT_SIZE_KEY,
    INTERVAL_LEVEL_KEY,
    PIXEL_FORMAT_KEY,
    PIXEL_FORMATS,
    QUANTIZATION_KEY,
    WARP_KEY,
    calibration_sha256,
)
from siwnet.picture_quality import needs_full_resolution, read_bands
from siwnet.regular_files import replacing
from siwnet.runtime.known_answers import KNOWN_ANSWERS_KEY, SelfTestError, check_model, read_answers
from siwnet.runtime.session import SessionSettings, open_session

WARP_PREFIX = "warp/"
OPSET = 18
MAX_MODEL_BYTES = 1 << 30  # a model larger than this is not a SIWNet model


@dataclass(frozen=True)
class BakeReport:
    warp: str
    frame_shape: tuple[int, ...]
    pixel_format: str
    scale: int


def load_model(path: str | os.PathLike, data: bytes | None = None) -> onnx.ModelProto:
    """The model at path; data: its bytes, already read (and checked under a trust policy), parsed instead."""
    path = Path(path)
    if data is None and not path.is_file():
        raise ExportError(f"{path}: model file not found")
    size = path.stat().st_size if data is None else len(data)
    if size > MAX_MODEL_BYTES:
        raise ExportError(f"{path}: {size} bytes is too large for a SIWNet model")
    try:
        return onnx.load(str(path)) if data is None else onnx.load_model_from_string(data)
    except Exception as error:  # onnx's own decode errors
        raise ExportError(
            f"{path}: not an ONNX model ({str(error).splitlines()[0][:200] if str(error) else error})"
        ) from None


def bake(
    model: onnx.ModelProto,
    calibration_text: str,
    pixel_format: str = "bgr",
    scale: int = 1,
    antialias: bool = False,
    model_name: str = "model",
    calibration_name: str = "calibration",
):
    """(baked ModelProto, BakeReport); ExportError or CalibrationError (one line) when refused."""
    if pixel_format not in PIXEL_FORMATS:
        raise ExportError(f"pixel format {pixel_format!r} is not one of {', '.join(PIXEL_FORMATS)}")
    if scale not in DECODE_REDUCTIONS:
        raise ExportError(
            f"scale {scale!r}: expected one of {', '.join(map(str, DECODE_REDUCTIONS))} (the JPEG decode reductions)"
        )
    metadata = {p.key: p.value for p in model.metadata_props}
    inputs = [i.name for i in model.graph.input]
    if FRAME_INPUT_NAME in inputs or INPUT_KEY in metadata:
        raise ExportError(
            f"{model_name}: already baked (its input is the camera frame); bake the plain model "
            f"whose input is {INPUT_NAME!r}"
        )
    if inputs != [INPUT_NAME] or INPUT_SIZE_KEY not in metadata:
        raise ExportError(
            f"{model_name}: not a SIWNet contract model (expected one input {INPUT_NAME!r} and "
            "siwnet metadata): export it with `siwnet export`"
        )
    level = float(metadata.get(INTERVAL_LEVEL_KEY, "nan"))
    if scale > 1 and needs_full_resolution(read_bands(metadata, level, model_name)):
        raise ExportError(
            f"{model_name}: its sharpness bands read full-resolution frames, so it cannot take frames at "
            f"1/{scale} scale: bake it at scale 1"
        )
    side = int(metadata[INPUT_SIZE_KEY])
    calibration = calibration_from_text(calibration_text, calibration_name)
    if tuple(calibration.bev_size) != (side, side):
        width, height = calibration.bev_size
        raise CalibrationError(
            f"{calibration_name}: the BEV is {width}x{height} but {model_name} takes "
            f"{side}x{side}: set bev_size: [{side}, {side}] in the calibration file"
        )
    scaled = calibration.scaled(scale)
    width, height = scaled.image_size
    if pixel_format == "nv12" and (width % 2 or height % 2):
        raise ExportError(
            f"{calibration_name}: NV12 needs an even frame size, the frame is {width}x{height}"
            + (f" at scale 1/{scale}" if scale > 1 else "")
        )
    tables = bev_gather(scaled, antialias)
    warp = warp_model(tables, pixel_format)
    baked = chain([(WARP_PREFIX, warp), ("", model)])
    baked.ir_version = model.ir_version
    baked.producer_name = "siwnet bake"
    baked_keys = {
        INPUT_KEY: FRAME_INPUT_NAME,
        PIXEL_FORMAT_KEY: pixel_format,
        FRAME_SIZE_KEY: f"{width},{height}",
        FRAME_SCALE_KEY: str(scale),
        CALIBRATION_SHA256_KEY: calibration_sha256(calibration_text.encode("utf-8")),
        CALIBRATION_KEY: calibration_text,
        WARP_KEY: tables.description,
    }
    for key, value in {**metadata, **baked_keys}.items():
        entry = baked.metadata_props.add()
        entry.key, entry.value = key, value
    _stamp_self_test(baked, model, metadata, model_name)
    onnx.checker.check_model(baked)
    shape = (height * 3 // 2, width) if pixel_format == "nv12" else (height, width, 3)
    return baked, BakeReport(tables.description, shape, pixel_format, scale)


def _stamp_self_test(baked: onnx.ModelProto, model: onnx.ModelProto, metadata: dict[str, str], model_name: str):
    """The baked model's known answers: the plain model's textures at the frame's size, answered
    here once the plain model has passed its own known answers here. The reference is the baked
    graph itself, for an int8 model run unfused (its QDQ arithmetic), since its int8 kernels
    are what the self-test checks on each CPU it runs on."""
    quantised = metadata.get(QUANTIZATION_KEY, "none") != "none"
    data = model.SerializeToString()
    try:
        check_model(
            open_session(data, SessionSettings(intra_op_threads=2)),
            data,
            metadata,
            quantised,
            model_name,
            "this machine",
        )
        specs, _ = read_answers(metadata[KNOWN_ANSWERS_KEY], model_name)
    except SelfTestError as error:
        raise ExportError(f"not baked: {error}") from None
    stamp_self_test(
        baked, baked, specs=specs, reference_settings=SessionSettings(intra_op_threads=2, optimize=not quantised)
    )


def warp_model(tables: BevGather, pixel_format: str) -> onnx.ModelProto:
    """frame (uint8, [N, H, W, 3] or NV12 [N, H*3/2, W]) -> bev (uint8 [N, S, S, 3], BGR).

    GatherElements on the flattened batch's bytes reads the neighbours: about 2 ns a byte in
    onnxruntime, where Gather copies each element with its own memcpy (25x slower), and a
    Scan over the frames costs more than the warp. So the tables hold one index per byte
    read, offset per frame of the batch.
    """
    width, height = tables.frame_size
    bev_width, bev_height = tables.bev_size
    pixels, samples = tables.rows.shape[1], tables.rows.shape[2]
    count = pixels * samples * 3  # bytes of one neighbour plane
    frame_bytes = width * height * 3 // 2 if pixel_format == "nv12" else width * height * 3
    # float32 holds every sum exactly: 255 * 2^15 < 2^24.
    nodes, initializers = [], []

    def const(name: str, value: np.ndarray) -> str:
        if name not in {i.name for i in initializers}:
            initializers.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    def node(op: str, inputs: list[str], output: str, **attributes) -> str:
        nodes.append(helper.make_node(op, inputs, [output], name=output, **attributes))
        return output

    flat = node("Reshape", [FRAME_INPUT_NAME, const("flat_shape", np.array([-1], np.int64))], "flat")
    batch = node(
        "Gather",
        [node("Shape", [FRAME_INPUT_NAME], "frame_shape"), const("zero", np.array(0, np.int64))],
        "batch",
        axis=0,
    )
    frame_index = node(
        "Range", [const("zero", np.array(0, np.int64)), batch, const("one", np.array(1, np.int64))], "frame_index"
    )
    offsets = node(
        "Unsqueeze",
        [
            node("Mul", [frame_index, const("frame_bytes", np.array(frame_bytes, np.int64))], "frame_start"),
            const("batch_axis", np.array([1], np.int64)),
        ],
        "offsets",
    )

    def gather(name: str, index: np.ndarray) -> str:
        """uint8 [N, len(index)]: the bytes at `index` (within one frame) of every frame."""
        per_frame = node(
            "Add", [const(f"{name}_index", index.reshape(1, -1).astype(np.int64)), offsets], f"{name}_batch_index"
        )
        flat_index = node("Reshape", [per_frame, "flat_shape"], f"{name}_flat_index")
        gathered = node("GatherElements", [flat, flat_index], f"{name}_bytes", axis=0)
        return node("Reshape", [gathered, const(f"{name}_rows", np.array([-1, index.size], np.int64))], f"{name}_u8")

    pixel = tables.pixel_indices().reshape(4, pixels * samples)  # neighbour-major
    if pixel_format == "nv12":
        rows, columns = tables.rows.reshape(-1), tables.columns.reshape(-1)
        chroma = height * width + (rows // 2) * width + (columns // 2) * 2
        yuv = [
            node("Cast", [gather(name, index)], f"{name}_float", to=TensorProto.FLOAT)
            for name, index in (("y", pixel.reshape(-1)), ("u", chroma), ("v", chroma + 1))
        ]
        bgr = _nv12_to_bgr(yuv, node, const)  # [N, 4 * P * S, 3]
        split = node("Reshape", [bgr, const("split_shape", np.array([-1, 4, count], np.int64))], "split")
        parts = [f"neighbour{k}" for k in range(4)]
        nodes.append(helper.make_node("Split", [split], parts, name="neighbours_apart", axis=1, num_outputs=4))
        planes = [
            node("Squeeze", [part, const("plane_axis", np.array([1], np.int64))], f"plane{k}")
            for k, part in enumerate(parts)
        ]
    else:
        channels = np.array([2, 1, 0] if pixel_format == "rgb" else [0, 1, 2], np.int64)
        index = pixel[..., None] * 3 + channels  # [4, P * S, 3] byte indices, BGR order
        planes = [
            node("Cast", [gather(f"neighbour{k}", index[k])], f"plane{k}", to=TensorProto.FLOAT) for k in range(4)
        ]
    # The weighted sum over the 4 neighbours as elementwise operators on whole planes (a
    # ReduceSum over the neighbour axis runs about 10x slower in onnxruntime).
    weights = np.repeat(tables.weights.reshape(4, pixels * samples, 1), 3, axis=2).reshape(4, -1)
    products = [
        node("Mul", [plane, const(f"weight{k}", weights[k].astype(np.float32))], f"weighted{k}")
        for k, plane in enumerate(planes)
    ]
    # Binary Adds: onnxruntime's variadic Sum runs far slower on these planes.
    total = node("Add", [node("Add", products[:2], "pair01"), node("Add", products[2:], "pair23")], "total")
    half = node("Add", [total, const("half", np.array(1 << (REMAP_BITS - 1), np.float32))], "rounded")
    scaled = node("Mul", [half, const("unit", np.array(2.0**-REMAP_BITS, np.float32))], "scaled")
    sample = node("Floor", [scaled], "sample")
    if samples > 1:
        sample = _area_average(sample, tables, node, const)
    shaped = node(
        "Reshape", [sample, const("bev_shape", np.array([-1, bev_height, bev_width, 3], np.int64))], "bev_float"
    )
    nodes.append(helper.make_node("Cast", [shaped], [INPUT_NAME], name="to_bev", to=TensorProto.UINT8))
    frame_shape = ["N", height * 3 // 2, width] if pixel_format == "nv12" else ["N", height, width, 3]
    graph = helper.make_graph(
        nodes,
        "bev_warp",
        [helper.make_tensor_value_info(FRAME_INPUT_NAME, TensorProto.UINT8, frame_shape)],
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.UINT8, ["N", bev_height, bev_width, 3])],
        initializers,
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])


def _area_average(sample: str, tables: BevGather, node, const) -> str:
    """cv2.INTER_AREA on integer factors, as bev_gather.area_average rounds it."""
    sx, sy = tables.supersample
    samples = sx * sy
    grouped = node("Reshape", [sample, const("group_shape", np.array([-1, samples, 3], np.int64))], "grouped")
    total = node("ReduceSum", [grouped, const("sample_axis", np.array([1], np.int64))], "area_total", keepdims=0)
    if (sx, sy) == (2, 2):
        plus = node("Add", [total, const("area_half", np.array(2.0, np.float32))], "area_plus")
        return node(
            "Floor", [node("Mul", [plus, const("quarter", np.array(0.25, np.float32))], "area_scaled")], "area_mean"
        )
    scaled = node("Mul", [total, const("inverse_area", np.array(1.0 / samples, np.float32))], "area_scaled")
    return node("Round", [scaled], "area_mean")  # half to even, as cvRound


def _nv12_to_bgr(planes: list[str], node, const) -> str:
    """BT.601 limited range (OpenCV's COLOR_YUV2BGR_NV12 coefficients), rounded and clipped to 0..255."""
    y, u, v = planes
    luma = node(
        "Mul",
        [
            node("Sub", [y, const("y_offset", np.array(16.0, np.float32))], "y_centred"),
            const("y_gain", np.array(1.164, np.float32)),
        ],
        "luma",
    )
    u0 = node("Sub", [u, const("uv_offset", np.array(128.0, np.float32))], "u_centred")
    v0 = node("Sub", [v, "uv_offset"], "v_centred")
    channels = []
    for name, u_gain, v_gain in (("b", 2.018, 0.0), ("g", -0.391, -0.813), ("r", 0.0, 1.596)):
        value = luma
        if u_gain:
            value = node(
                "Add",
                [value, node("Mul", [u0, const(f"{name}_u", np.array(u_gain, np.float32))], f"{name}_from_u")],
                f"{name}_u_sum",
            )
        if v_gain:
            value = node(
                "Add",
                [value, node("Mul", [v0, const(f"{name}_v", np.array(v_gain, np.float32))], f"{name}_from_v")],
                f"{name}_v_sum",
            )
        clipped = node(
            "Clip",
            [
                node("Round", [value], f"{name}_round"),
                const(f"{name}_low", np.array(0.0, np.float32)),
                const(f"{name}_high", np.array(255.0, np.float32)),
            ],
            f"{name}_clip",
        )
        channels.append(node("Unsqueeze", [clipped, const("channel_axis", np.array([2], np.int64))], f"{name}_channel"))
    return node("Concat", channels, "bgr", axis=2)


def write_baked(proto: onnx.ModelProto, path: str | os.PathLike) -> None:
    """Atomic write (regular files only), as the export writes models."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as file:
        file.write(proto.SerializeToString())
