"""Fixtures of the export tests: an int8 per-track model built as `make demo-tracks-int8` builds one."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def activation_textures() -> np.ndarray:
    """48 road-like BEVs (the self-test's generator) for the activation ranges."""
    from siwnet.runtime.known_answers import TextureSpec, known_inputs

    specs = [TextureSpec(500 + k, (120 + k % 60, 115 + k % 50, 110 + k % 40), (40, 38, 36)) for k in range(48)]
    return known_inputs(specs, (324, 324, 3))


@pytest.fixture(scope="session")
def tracks_int8_model(tracks_model, activation_textures, tmp_path_factory):
    """The int8 model of the untrained-heads tracks model (conftest's tracks_model), by the export's
    recipe, through its self-test: (path, the int8 ModelProto)."""
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime.quantization")
    from siwnet.export.onnx_export import save_model
    from siwnet.export.track_int8 import requantize_tracks_model

    path, _, _ = tracks_model
    from siwnet.export.self_test import stamp_self_test

    fp32 = onnx.load(str(path))
    model = requantize_tracks_model(fp32, activation_textures)
    # Its self-test checked here, as pass_gate does after its drift check (on textures, not held-out
    # frames of every road state and lighting, the gate itself has nothing to judge).
    stamp_self_test(model, fp32, activation_textures)
    out = tmp_path_factory.mktemp("tracks-int8") / "tracks-int8.onnx"
    save_model(model, out)
    return out, model
