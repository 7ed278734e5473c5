"""Bundled SIWNet models (trained on synthetic scenes only; see MODEL_CARD.md)."""

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
DEFAULT_MODEL = FOLDER / "siwnet-demo.onnx"
DEFAULT_INT8_MODEL = FOLDER / "siwnet-demo-int8.onnx"
