"""Deployment side of SIWNet: frames, the onnxruntime session, FrictionEstimator, the
siwnet-infer folder run and the profiler.

Imports only numpy, OpenCV, PyYAML, onnxruntime and the standard library (plus
siwnet.calibration and siwnet.model_contract): what a board installs.
"""
