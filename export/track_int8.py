"""The int8 model of a per-track fp32 model (export/track_model.py), by the int8 export's own recipe.

A tracks model is the whole-ROI contract graph with the track heads reading the
backbone's feature map (the tensor the whole-ROI head pools). It is cut into three
parts: the float preprocessing, the network (its outputs the whole-ROI head's two and
that feature map), and everything after them (the whole-ROI interval layer and the track
heads with theirs). The network is quantised by siwnet.export.quantize.quantize_network,
exactly as for a whole-ROI model, so both heads read the same dequantised feature map;
the track heads stay float like the whole-ROI heads. The int8 gate (pass_gate) then holds
the track outputs to the same drift limits as the whole-ROI ones.
"""

from __future__ import annotations

import numpy as np
import onnx
import onnx.utils

from siwnet.export import ExportError
from siwnet.export.graph_chain import chain
from siwnet.export.ir_version import lower_ir_version
from siwnet.export.onnx_export import NETWORK_INPUT, NETWORK_OUTPUTS, set_metadata
from siwnet.export.quantize import QUANTIZATION_BY_ACTIVATIONS, Recipe, quantize_network
from siwnet.export.self_test import stamp_self_test
from siwnet.export.track_model import feature_map_name
from siwnet.model_contract import INPUT_NAME, OUTPUT_NAMES, QUANTIZATION_KEY, TRACK_OUTPUT_NAMES, TRACKS_KEY


def is_tracks_model(model: onnx.ModelProto) -> bool:
    """Whether the model names wheel tracks in its metadata (a per-track model)."""
    return any(p.key == TRACKS_KEY for p in model.metadata_props)


def requantize_tracks_model(
    fp32: onnx.ModelProto, activation_bevs: np.ndarray, recipe: Recipe | None = None
) -> onnx.ModelProto:
    """The int8 model of a per-track fp32 model, with the fp32 model's metadata and its known answers
    (every output, the track outputs among them), not yet checked: pass_gate gates and checks it."""
    # Picture-quality bands carry over (the int8 gate holds the outputs to the fp32 ones); `siwnet
    # picture-bands` refits them on the int8 model's own outputs.
    metadata = {p.key: p.value for p in fp32.metadata_props}
    if metadata.get(QUANTIZATION_KEY) != "none":
        raise ExportError(
            f"not an fp32 SIWNet model ({QUANTIZATION_KEY} "
            f"{metadata.get(QUANTIZATION_KEY, 'missing')}): give the fp32 tracks model"
        )
    outputs = [o.name for o in fp32.graph.output]
    if TRACKS_KEY not in metadata or outputs != [*OUTPUT_NAMES, *TRACK_OUTPUT_NAMES]:
        raise ExportError(
            f"not a per-track model (outputs {', '.join(outputs)}): give a model built by `make demo-tracks`"
        )
    if len(activation_bevs) == 0:
        raise ExportError("no activation frames")
    feature_map = feature_map_name(fp32)
    extractor = onnx.utils.Extractor(onnx.shape_inference.infer_shapes(fp32))
    pre = extractor.extract_model([INPUT_NAME], [NETWORK_INPUT])
    network = extractor.extract_model([NETWORK_INPUT], [*NETWORK_OUTPUTS, feature_map])
    heads = extractor.extract_model([*NETWORK_OUTPUTS, feature_map], outputs)
    recipe = recipe or Recipe()
    int8_pre, quantised = quantize_network(network, pre, activation_bevs, recipe)
    if feature_map not in {o.name for o in quantised.graph.output}:
        raise ExportError(f"the quantised network lost its output {feature_map!r}, which the track heads read")
    int8 = chain([("preprocess/", int8_pre), ("network/", quantised), ("heads/", heads)])
    onnx.checker.check_model(int8, full_check=True)
    set_metadata(int8, metadata | {QUANTIZATION_KEY: QUANTIZATION_BY_ACTIVATIONS[recipe.activations]})
    # Verified where it counts: pass_gate measures the drift first (so a model whose tracks drift is
    # refused with the gate's figures, not a single known answer) and then stamps and checks the self-test.
    stamp_self_test(int8, fp32, activation_bevs, verify=False)
    return lower_ir_version(int8)
