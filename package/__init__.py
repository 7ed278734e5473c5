"""SIWNet runtime: winter road friction with an uncertainty interval from one camera frame.

This folder is the top of the `siwnet` import tree: the version, `python -m siwnet`, and
model_contract.py, the ONNX model contract that every layer shares (it imports nothing of
the project, so calibration, runtime, export and synth may all depend on it). The
subpackages live in the top-level folders named in pyproject.toml. It is not named
`siwnet/` so that a folder in the repository root never shadows an installed package.
"""

__version__ = "0.1.0"
