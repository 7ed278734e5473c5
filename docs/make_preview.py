"""Make docs/preview.png: a synthetic road frame of the bundled camera, previewed.

    python docs/make_preview.py [--output docs/preview.png]

The frame is a flat winter road texture (asphalt grain, snow patches, lane markings)
rendered through the calibration's own image_from_ground, then passed to
`siwnet calibrate preview` like any camera frame.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2

from siwnet.calibration import geometry
from siwnet.calibration.ground_drawing import draw_ground_frame, road_texture
from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.commands.calibrate import main as calibrate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=Path(__file__).resolve().parent / "preview.png")
    parser.add_argument("--width", type=int, default=1400)
    args = parser.parse_args()
    calibration = load_calibration(DEFAULT_CAMERA)
    mount = calibration.mount
    image_from_ground = geometry.image_from_ground(
        calibration.camera_matrix, mount["height_m"], mount["pitch_deg"], mount["roll_deg"], mount["yaw_deg"]
    )
    texture = road_texture(seed=7, x_near=3.0, x_far=80.0, half_width_m=14.0, metres_per_texel=0.02)
    frame = draw_ground_frame(calibration.image_size, image_from_ground, texture, supersample=2)
    with tempfile.TemporaryDirectory() as folder:
        frame_path = Path(folder) / "frame.png"
        cv2.imwrite(str(frame_path), frame)
        argv = ["preview", str(DEFAULT_CAMERA), str(frame_path), "-o", str(args.output), "--width", str(args.width)]
        return calibrate(argv, prog="siwnet calibrate")


if __name__ == "__main__":
    sys.exit(main())
