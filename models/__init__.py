"""Bundled SIWNet models (trained on synthetic scenes only; see MODEL_CARD.md)."""

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
DEFAULT_MODEL = FOLDER / "siwnet-demo.onnx"
DEFAULT_INT8_MODEL = FOLDER / "siwnet-demo-int8.onnx"
# The same fp32 model with per-wheel-track outputs (`make demo-tracks`; docs/model-contract.md).
TRACKS_MODEL = FOLDER / "siwnet-demo-tracks.onnx"
