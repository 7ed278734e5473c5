"""The lowest ONNX IR version a model needs, so that the oldest onnxruntime that can open it does.

The exporter stamps a model with the IR version of the onnx package that wrote it (10 for
onnx 1.16 to 1.17, 11 and up later), yet every onnxruntime before 1.18 refuses IR 10
("Unsupported model IR version: 10, max supported IR version: 9"). What a model needs is
the IR version of its opsets (ai.onnx opset 15 to 18: IR 8) and of its element types
(float8: IR 9, 4-bit integers: IR 10, float4: IR 11); nothing else in the format changed
the graph's meaning. Every writer of a SIWNet model (fp32, int8, baked) calls
`lower_ir_version` on the finished model, which also records the oldest onnxruntime
release known to open it (siwnet.onnx_versions) in the metadata.
"""

from __future__ import annotations

import onnx
from onnx import TensorProto, helper

from siwnet.model_contract import MIN_ONNXRUNTIME_KEY
from siwnet.onnx_versions import ModelVersions, oldest_release

# Element types that need a newer IR than the opsets alone (onnx/onnx.proto, IR_VERSION notes).
TYPE_IR_VERSIONS = {
    **{t: 9 for t in ("FLOAT8E4M3FN", "FLOAT8E4M3FNUZ", "FLOAT8E5M2", "FLOAT8E5M2FNUZ")},
    **{t: 10 for t in ("UINT4", "INT4")},
    **{t: 11 for t in ("FLOAT4E2M1",)},
}


def lowest_ir_version(model: onnx.ModelProto) -> int:
    """The lowest IR version that holds this model's opsets, element types and functions."""
    needed = helper.find_min_ir_version_for(list(model.opset_import), ignore_unknown=True)
    types = _element_types(model)
    for name, ir in TYPE_IR_VERSIONS.items():
        if getattr(TensorProto, name, None) in types:
            needed = max(needed, ir)
    if any(f.overload for f in model.functions):  # overloaded local functions arrived in IR 10
        needed = max(needed, 10)
    return needed


def lower_ir_version(model: onnx.ModelProto) -> onnx.ModelProto:
    """Stamp the model (in place) with its lowest IR version and the oldest onnxruntime that opens it.

    Returns the model, so that a writer can call it on the way to onnx.save.
    """
    model.ir_version = lowest_ir_version(model)
    versions = ModelVersions(model.ir_version, {o.domain: o.version for o in model.opset_import})
    oldest = oldest_release(versions)
    for prop in list(model.metadata_props):
        if prop.key == MIN_ONNXRUNTIME_KEY:
            model.metadata_props.remove(prop)
    if oldest is not None:
        model.metadata_props.add(key=MIN_ONNXRUNTIME_KEY, value=f"{oldest[0]}.{oldest[1]}")
    return model


def _element_types(model: onnx.ModelProto) -> set[int]:
    """Every element type the model names: tensors, values, Cast targets and constants, in
    the main graph, its subgraphs (If, Loop, Scan bodies) and its local functions."""
    types: set[int] = set()

    def nodes(node_list) -> None:
        for node in node_list:
            for attribute in node.attribute:
                if attribute.type == onnx.AttributeProto.INT and attribute.name in ("to", "output_dtype", "dtype"):
                    types.add(attribute.i)
                elif attribute.type == onnx.AttributeProto.TENSOR:
                    types.add(attribute.t.data_type)
                elif attribute.type == onnx.AttributeProto.GRAPH:
                    graph(attribute.g)
                elif attribute.type == onnx.AttributeProto.GRAPHS:
                    for g in attribute.graphs:
                        graph(g)

    def graph(g: onnx.GraphProto) -> None:
        types.update(t.data_type for t in g.initializer)
        types.update(t.values.data_type for t in g.sparse_initializer)
        types.update(v.type.tensor_type.elem_type for v in list(g.input) + list(g.output) + list(g.value_info))
        nodes(g.node)

    graph(model.graph)
    for function in model.functions:
        nodes(function.node)
    return types
