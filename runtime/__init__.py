"""The estimator core of the deployment side: frame bytes in, a checked Estimate out.

The onnxruntime session, the strict frame decode, FrictionEstimator (decode, warp, model),
the truncated-normal maths and fusion along a drive. Imports numpy, OpenCV, PyYAML,
onnxruntime, simplejpeg and the standard library, plus siwnet.calibration and the model
contract: what a board installs.
"""
