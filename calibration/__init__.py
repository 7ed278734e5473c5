"""Per-camera calibration: the calibration file, ground geometry and the bird's-eye-view warp.

Imports only numpy, OpenCV, PyYAML and the standard library (and the model contract's
input size, the default BEV size); nothing of the runtime or the commands.
"""
