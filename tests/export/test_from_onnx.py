"""A checkpoint read back from the bundled float model computes what the model computes."""

import numpy as np
import pytest

pytest.importorskip("torch")

from siwnet.export import ExportError
from siwnet.export.from_onnx import checkpoint_from_onnx
from siwnet.export.onnx_export import DeployedSIWNet, parity_images, run_onnx, run_torch
from siwnet.models import DEFAULT_INT8_MODEL, DEFAULT_MODEL
from siwnet.runtime.session import open_session


@pytest.mark.slow
def test_the_bundled_model_read_back_matches_onnxruntime():
    checkpoint = checkpoint_from_onnx(DEFAULT_MODEL)
    contract_scale = float(dict(open_session(DEFAULT_MODEL).get_modelmeta().custom_metadata_map)["siwnet.sigma_scale"])
    bevs = parity_images(count=3)
    torch_out = run_torch(
        DeployedSIWNet(checkpoint.model(), checkpoint.mean, checkpoint.std, 0.9, contract_scale), bevs
    )
    onnx_out = run_onnx(DEFAULT_MODEL, bevs)
    for name in ("friction", "sigma", "lower", "upper"):
        assert np.max(np.abs(torch_out[name] - onnx_out[name])) < 2e-5, name
    assert "synthetic" in checkpoint.trained_on and len(checkpoint.mean) == 3


def test_an_int8_model_or_a_non_model_is_refused(tmp_path):
    with pytest.raises(ExportError, match="int8 model"):
        checkpoint_from_onnx(DEFAULT_INT8_MODEL)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(ExportError, match="not an ONNX model"):
        checkpoint_from_onnx(junk)
