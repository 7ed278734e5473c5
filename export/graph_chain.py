"""Chain ONNX graphs end to end into one model: the outputs of one feed the inputs of the next.

The INT8 export assembles its contract graph from three parts (float preprocessing, the
quantised network, the float interval layer), each exported or quantised on its own.
Inner names of every part get the part's prefix, so two parts can never collide; the
tensors that link the parts, the first part's inputs and the last part's outputs keep
their names.
"""

from __future__ import annotations

import itertools

import onnx
from onnx import helper

STANDARD_DOMAINS = ("", "ai.onnx")


def chain(parts: list[tuple[str, onnx.ModelProto]]) -> onnx.ModelProto:
    """One model from (prefix, model) parts, where each part's input names are outputs
    of the part before it (by name). Opsets are merged (highest version per domain)."""
    if not parts:
        raise ValueError("nothing to chain")
    for (_, before), (name, after) in itertools.pairwise(parts):
        produced = {o.name for o in before.graph.output}
        missing = [i.name for i in after.graph.input if i.name not in produced]
        if missing:
            raise ValueError(f"part {name!r} needs {', '.join(missing)}, which the part before it does not output")
    first, last = parts[0][1].graph, parts[-1][1].graph
    links = {o.name for _, m in parts[:-1] for o in m.graph.output}
    kept = links | {i.name for i in first.input} | {o.name for o in last.output}

    nodes, initializers, opsets = [], [], {}
    for prefix, model in parts:
        rename = _renamer(prefix, kept)
        for node in model.graph.node:
            copy = onnx.NodeProto()
            copy.CopyFrom(node)
            copy.name = prefix + node.name if node.name else ""
            copy.input[:] = [rename(name) for name in node.input]
            copy.output[:] = [rename(name) for name in node.output]
            nodes.append(copy)
        for tensor in model.graph.initializer:
            copy = onnx.TensorProto()
            copy.CopyFrom(tensor)
            copy.name = rename(tensor.name)
            initializers.append(copy)
        used = {node.domain for node in model.graph.node}
        for opset in model.opset_import:
            # Optimisers list every domain they know; keep only those a node uses.
            if opset.domain in used or opset.domain in STANDARD_DOMAINS:
                opsets[opset.domain] = max(opsets.get(opset.domain, 0), opset.version)

    graph = helper.make_graph(
        nodes, parts[-1][1].graph.name or "chained", list(first.input), list(last.output), initializers
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid(d, v) for d, v in sorted(opsets.items())])
    model.ir_version = max(m.ir_version for _, m in parts)
    return model


def _renamer(prefix: str, kept: set[str]):
    def rename(name: str) -> str:
        # "" marks an omitted optional input and must stay empty.
        return name if not name or name in kept else prefix + name

    return rename
