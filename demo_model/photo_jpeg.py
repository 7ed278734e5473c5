"""A real photograph as PNG and as JPEG q60 through the deployed pipeline: how far the friction moves.

    python demo_model/photo_jpeg.py MODEL.onnx [MODEL.onnx ...] [--quality 60]

scikit-image's bundled photographs (benchmarks/frame_checks.py's list, those the frame checks
accept), resized to the bundled camera's 1920x1024, each encoded as PNG and as JPEG at the
quality and run through FrictionEstimator (decode, frame checks, warp, model) as siwnet-infer
runs them. Prints |friction(PNG) - friction(JPEG)| per photograph and model.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
from frame_checks import photographs

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.runtime.estimator import FrictionEstimator, UnusableFrameError


def changes(model: str, quality: int) -> list[float | None]:
    """Per photograph: |friction(PNG) - friction(JPEG at quality)|, None where the frame checks refuse either."""
    estimator = FrictionEstimator(model, DEFAULT_CAMERA)
    out: list[float | None] = []
    for image in photographs((1920, 1024)):
        values = []
        for suffix, parameters in ((".png", []), (".jpg", [cv2.IMWRITE_JPEG_QUALITY, quality])):
            data = cv2.imencode(suffix, image, parameters)[1].tobytes()
            try:
                frame, scale = estimator.check_frame(estimator.decode(data), data)
                bev = estimator.warp(frame)
            except UnusableFrameError:
                values.append(None)
                continue
            values.append(float(estimator.estimate_bevs(bev[None], picture_scales=[scale]).friction[0]))
        out.append(None if None in values else abs(values[0] - values[1]))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("models", nargs="+")
    parser.add_argument("--quality", type=int, default=60)
    args = parser.parse_args()
    for model in args.models:
        found = changes(model, args.quality)
        known = np.array([v for v in found if v is not None])
        print(
            f"{model}: {len(known)} photographs (refused: {len(found) - len(known)}); |PNG - JPEG q{args.quality}| "
            f"median {np.median(known):.4f}, max {known.max():.4f}, within 0.02: {int(np.sum(known <= 0.02))}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
