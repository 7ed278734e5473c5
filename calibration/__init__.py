"""Per-camera calibration: the calibration file, ground geometry and the bird's-eye-view warp.

Imports only numpy, OpenCV, PyYAML and the standard library.
"""
