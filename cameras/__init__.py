"""Bundled camera calibration files."""

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
# The SeeingThroughFog stereo-left camera, 1920x1024, the camera of the SIWNet paper.
DEFAULT_CAMERA = FOLDER / "seeingthroughfog_stereo_left.yaml"
