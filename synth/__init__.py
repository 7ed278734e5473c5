"""Synthetic winter road scenes with grip labels, drawn through a calibrated camera.

Imports only numpy, OpenCV, PyYAML and the standard library (plus siwnet.calibration, the
runtime's frame reader and the model contract's grip range). `siwnet synth`
(commands/synth.py) writes a data set with synth/dataset.py; a frame is planned in
scene.py (drives, states, lighting, vehicle), its road texture made in ground.py, the
camera set up once in view.py, and the frame composed and labelled in draw.py.
"""


class SynthError(ValueError):
    """A data set that cannot be written as asked (one-line message)."""
