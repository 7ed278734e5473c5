"""Rendering cost of synthetic frames: CPU time per stage, and frames/s with 1 and 2 workers.

    python benchmarks/synth_speed.py [--frames 60] [--size 1920x1024]

CPU times are medians over the frames (process time, so other load on the machine
inflates them less than wall time); the worker runs render the same frames side by side.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import cv2
import numpy as np

from siwnet.calibration.reading import load_calibration
from siwnet.cameras import DEFAULT_CAMERA
from siwnet.synth.dataset import write_dataset
from siwnet.synth.drawing import FrameDrawer
from siwnet.synth.ground import draw_ground
from siwnet.synth.lighting import PALETTES
from siwnet.synth.scene import plan_frames
from siwnet.synth.view import CameraView, check_drawing_size, scaled_calibration


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--size", default="1920x1024")
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args()
    calibration = scaled_calibration(load_calibration(DEFAULT_CAMERA), *check_drawing_size(args.size))

    cv2.setNumThreads(1)
    view = CameraView(calibration)
    drawer = FrameDrawer(view)
    plan = plan_frames(args.frames, args.seed)
    ground_ms, frame_ms, jpeg_ms = [], [], []
    for spec in plan:
        rng = np.random.default_rng(list(spec.seed))
        start = time.process_time()
        draw_ground(view.grid, spec, rng, PALETTES[spec.drive.lighting], view.fresnel, view.distance)
        ground_ms.append(1e3 * (time.process_time() - start))
        start = time.process_time()
        frame = drawer.draw(spec)
        frame_ms.append(1e3 * (time.process_time() - start))
        start = time.process_time()
        cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        jpeg_ms.append(1e3 * (time.process_time() - start))
    texels = view.grid.rows * view.grid.cols
    print(
        f"{args.size}, road texture {view.grid.cols}x{view.grid.rows} ({texels / 1e6:.2f} Mtexel), "
        f"{args.frames} frames, 1 thread, CPU ms per frame (median):"
    )
    print(
        f"  road texture {np.median(ground_ms):.1f}, whole frame {np.median(frame_ms):.1f} "
        f"(layers, vehicle, tone, labels {np.median(frame_ms) - np.median(ground_ms):.1f}), "
        f"JPEG {np.median(jpeg_ms):.1f}"
    )

    rates = {}
    with tempfile.TemporaryDirectory() as folder:
        for workers in (1, 2):
            out = os.path.join(folder, f"w{workers}")
            summary = write_dataset(out, args.frames, args.seed, calibration, workers=workers)
            rates[workers] = summary.count / summary.seconds
    print(
        f"  siwnet synth, wall: {rates[1]:.1f} frames/s with 1 worker, {rates[2]:.1f} with 2 "
        f"(x{rates[2] / rates[1]:.2f}); load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
