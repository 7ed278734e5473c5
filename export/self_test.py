"""The self-test every exported model carries (runtime/known_answers.py checks it at load).

Stamped last, after every other metadata key, since the known answers are the reference
model's outputs on the finished graph and the hash covers that graph. The stamped model
must pass its own self-test here, or it is not written.
"""

from __future__ import annotations

import onnx
import onnxruntime as ort

from siwnet.export import ExportError
from siwnet.model_contract import OUTPUT_NAMES, QUANTIZATION_KEY, TRACK_OUTPUT_NAMES
from siwnet.runtime.known_answers import (
    GRAPH_SHA256_KEY,
    KNOWN_ANSWERS_KEY,
    SelfTestError,
    TextureSpec,
    answers_metadata,
    check_model,
    graph_sha256,
    known_outputs,
    texture_specs,
)
from siwnet.runtime.session import SessionSettings, open_session


def stamp_self_test(
    model: onnx.ModelProto,
    reference: onnx.ModelProto,
    bevs=None,
    verify: bool = True,
    specs: list[TextureSpec] | None = None,
    reference_settings: SessionSettings | None = None,
) -> None:
    """Store the known answers (reference's outputs on textures matched to `bevs`, road-like
    defaults without them, or the given texture specs) and the graph's hash in `model`;
    ExportError if it fails them here.

    verify=False only for test models whose outputs are broken on purpose."""
    quantised = {p.key: p.value for p in model.metadata_props}.get(QUANTIZATION_KEY, "none") != "none"
    specs = specs if specs is not None else texture_specs(bevs, quantised)
    reference_session = open_session(
        reference.SerializeToString(), reference_settings or SessionSettings(intra_op_threads=2)
    )
    # A per-track model's track outputs are known answers too.
    present = {o.name for o in reference_session.get_outputs()}
    outputs = known_outputs(reference_session, specs, [*OUTPUT_NAMES, *(n for n in TRACK_OUTPUT_NAMES if n in present)])
    metadata = {p.key: p.value for p in model.metadata_props if p.key not in (KNOWN_ANSWERS_KEY, GRAPH_SHA256_KEY)}
    metadata[KNOWN_ANSWERS_KEY] = answers_metadata(specs, outputs)
    metadata[GRAPH_SHA256_KEY] = graph_sha256(model.SerializeToString())  # metadata lies outside the graph
    del model.metadata_props[:]
    for key, value in metadata.items():
        model.metadata_props.add(key=key, value=value)
    if not verify:
        return
    data = model.SerializeToString()
    session = open_session(data, SessionSettings(intra_op_threads=2))
    try:
        check_model(
            session, data, metadata, quantised, "the model", f"this machine (onnxruntime {ort.__version__}, CPU)"
        )
    except SelfTestError as error:
        raise ExportError(f"not written: {error}") from None
