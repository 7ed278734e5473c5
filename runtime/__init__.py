"""Deployment side of SIWNet: onnxruntime session, siwnet-infer, profiling, evaluation.

Imports only numpy, OpenCV, PyYAML, onnxruntime and the standard library.
"""
