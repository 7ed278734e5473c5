"""The network of an fp32 contract model rewritten to take the picture's own pixel values.

The fp32 graph normalises each channel (pixel * scale + offset) before the 7x7 stem
convolution, whose zero padding is a zero *normalised* value. Quantising that input
spreads 256 pixel values over a range the quantiser picks, so the input's codes are not
the pixels any more, and on x86 without VNNI the U8S8 kernels' 16-bit pair sums
(VPMADDUBSW) overflow on it. Here instead:

- the scale goes into the stem's weights and the offset into its bias, which is exact
  for every output the padding does not reach;
- the padding is made explicit in the preprocessing, with the pixel value that
  normalises to zero (the training mean), and the stem pads no more, so the border
  outputs are exact too;
- the network's input is then the padded picture in pixel units: quantised with scale 1
  and zero point 0, its codes are the pixel values 0 ... 255 themselves (only the
  border's mean value rounds to the nearest integer).

The stem is then quantised U8U8 (uint8 weights as well, siwnet.export.quantize): MLAS
widens both operands to 16 bits and sums pairs in 32 bits (VPMADDWD on AVX2, VPDPWSSD
with AVX-512 VNNI), so no CPU saturates on it.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from siwnet.export import ExportError
from siwnet.model_contract import INPUT_NAME

PIXEL_INPUT = "x"  # the network's input name, as in the fp32 contract graph's parts


def _initializers(model: onnx.ModelProto) -> dict[str, np.ndarray]:
    return {tensor.name: numpy_helper.to_array(tensor) for tensor in model.graph.initializer}


def channel_affine(pre: onnx.ModelProto) -> tuple[np.ndarray, np.ndarray]:
    """(scale, offset) per input channel of the fp32 preprocessing graph (Transpose, Cast, Mul, Add)."""
    ops = [node.op_type for node in pre.graph.node]
    if ops != ["Transpose", "Cast", "Mul", "Add"]:
        raise ExportError(f"unexpected fp32 preprocessing ({', '.join(ops)}): give a model written by siwnet export")
    values = _initializers(pre)
    scale, offset = (values[pre.graph.node[i].input[1]] for i in (2, 3))
    return (
        scale.reshape(scale.shape[1], -1)[:, 0].astype(np.float64),
        offset.reshape(offset.shape[1], -1)[:, 0].astype(np.float64),
    )


def stem_padding(network: onnx.ModelProto) -> int:
    """The stem convolution's (symmetric) padding."""
    stem = _stem(network)
    pads = next((list(a.ints) for a in stem.attribute if a.name == "pads"), [0, 0, 0, 0])
    if len(set(pads)) != 1:
        raise ExportError(f"the stem convolution pads unevenly ({pads})")
    return pads[0]


def _stem(network: onnx.ModelProto) -> onnx.NodeProto:
    stems = [node for node in network.graph.node if node.op_type == "Conv" and node.input[0] == PIXEL_INPUT]
    if len(stems) != 1:
        raise ExportError("the network's input does not feed one stem convolution")
    return stems[0]


def pixel_preprocessing(pre: onnx.ModelProto, padding: int) -> onnx.ModelProto:
    """uint8 BGR NHWC -> float NCHW pixels padded by `padding` with each channel's mean pixel value.

    Pad(pixel - mean) + mean: a row-shaped [1, 3, 1, W] mean, so the broadcast runs along
    whole rows whichever layout onnxruntime picks (siwnet.export.onnx_export.Preprocess)."""
    scale, offset = channel_affine(pre)
    mean_pixel = (-offset / scale).astype(np.float32)  # the pixel value that normalises to 0
    side = pre.graph.input[0].type.tensor_type.shape.dim[1].dim_value
    inner, outer = (
        np.ascontiguousarray(np.broadcast_to(mean_pixel[None, :, None, None], (1, 3, 1, w)))
        for w in (side, side + 2 * padding)
    )
    nodes = [
        helper.make_node("Transpose", [INPUT_NAME], ["nchw"], name="to_nchw", perm=[0, 3, 1, 2]),
        helper.make_node("Cast", ["nchw"], ["pixels"], name="to_float", to=TensorProto.FLOAT),
        helper.make_node("Sub", ["pixels", "mean_inner"], ["centred"], name="centre"),
        helper.make_node("Pad", ["centred", "pads"], ["padded"], name="pad", mode="constant"),
        helper.make_node("Add", ["padded", "mean_outer"], [PIXEL_INPUT], name="uncentre"),
    ]
    pads = np.array([0, 0, padding, padding, 0, 0, padding, padding], np.int64)
    graph = helper.make_graph(
        nodes,
        "pixel_preprocessing",
        [pre.graph.input[0]],
        [
            helper.make_tensor_value_info(
                PIXEL_INPUT, TensorProto.FLOAT, ["N", 3, side + 2 * padding, side + 2 * padding]
            )
        ],
        [
            numpy_helper.from_array(inner, "mean_inner"),
            numpy_helper.from_array(outer, "mean_outer"),
            numpy_helper.from_array(pads, "pads"),
        ],
    )
    model = helper.make_model(graph, opset_imports=list(pre.opset_import))
    model.ir_version = pre.ir_version
    return model


def pixel_network(network: onnx.ModelProto, pre: onnx.ModelProto) -> onnx.ModelProto:
    """The network with the preprocessing's scale and offset folded into an unpadded stem."""
    scale, offset = channel_affine(pre)
    folded = onnx.ModelProto()
    folded.CopyFrom(network)
    stem = _stem(folded)
    padding = stem_padding(folded)
    values = {tensor.name: tensor for tensor in folded.graph.initializer}
    weight = numpy_helper.to_array(values[stem.input[1]]).astype(np.float64)
    bias = (
        numpy_helper.to_array(values[stem.input[2]]).astype(np.float64)
        if len(stem.input) > 2
        else np.zeros(weight.shape[0])
    )
    # conv(x * s + o) = conv_{W * s}(x) + sum(W * o): the offset is a constant input, so a bias.
    bias = bias + np.einsum("ochw,c->o", weight, offset)
    weight = weight * scale[None, :, None, None]
    values[stem.input[1]].CopyFrom(numpy_helper.from_array(weight.astype(np.float32), stem.input[1]))
    bias_name = stem.input[2] if len(stem.input) > 2 else stem.input[1] + "_bias"
    if len(stem.input) > 2:
        values[bias_name].CopyFrom(numpy_helper.from_array(bias.astype(np.float32), bias_name))
    else:
        folded.graph.initializer.append(numpy_helper.from_array(bias.astype(np.float32), bias_name))
        stem.input.append(bias_name)
    for attribute in stem.attribute:
        if attribute.name == "pads":
            attribute.ints[:] = [0, 0, 0, 0]
    dims = folded.graph.input[0].type.tensor_type.shape.dim
    for axis in (2, 3):
        dims[axis].dim_value += 2 * padding
    return folded
