"""Does a camera change move the friction through the picture's luma or its colour?

For each frame of a labelled set and each benign change of `siwnet robustness`: the model's
friction on the changed frame, on the frame with only the change's luma (Y of YCrCb, the
colour kept as it was) and with only its colour (Cr, Cb; the luma kept). p99 |change of
friction| against the unchanged frame for each.

    python benchmarks/change_parts.py MODEL LABELS_CSV CAMERA
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from siwnet.labelled import corruptions
from siwnet.labelled.corruptions import Corruption
from siwnet.labelled.labels import read_labels
from siwnet.runtime import frames
from siwnet.runtime.estimator import FrictionEstimator

CHANGES = [Corruption("jpeg", 60), Corruption("jpeg", 40), Corruption("exposure", 0.9), Corruption("exposure", 1.1)]
CHANGES += [Corruption("blur", 1), Corruption("noise", 3), Corruption("shake", 2)]
PARTS = ("whole", "luma only", "colour only")


def parts(frame: np.ndarray, changed: np.ndarray) -> list[np.ndarray]:
    before, after = cv2.cvtColor(frame, cv2.COLOR_BGR2YCrCb), cv2.cvtColor(changed, cv2.COLOR_BGR2YCrCb)
    luma, colour = before.copy(), after.copy()
    luma[..., 0], colour[..., 0] = after[..., 0], before[..., 0]
    return [changed, cv2.cvtColor(luma, cv2.COLOR_YCrCb2BGR), cv2.cvtColor(colour, cv2.COLOR_YCrCb2BGR)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("labels", help="labels CSV of the frames")
    parser.add_argument("camera")
    args = parser.parse_args()
    estimator = FrictionEstimator(args.model, calibration=args.camera)
    changes: dict[tuple[str, str], list[float]] = {}
    for number, labelled in enumerate(read_labels(Path(args.labels)).frames):
        frame = frames.decode_frame(frames.read_frame_bytes(labelled.image))
        pictures = [frame]
        for change in CHANGES:
            rng = np.random.default_rng([number, len(pictures)])
            pictures += parts(frame, corruptions.corrupt(frame, change, rng))
        friction = estimator.estimate_bevs(np.stack([estimator.warp(p).copy() for p in pictures])).friction
        for index, change in enumerate(CHANGES):
            for offset, part in enumerate(PARTS):
                moved = abs(float(friction[1 + 3 * index + offset]) - float(friction[0]))
                changes.setdefault((change.label, part), []).append(moved)
    print("p99 |change of friction|: " + ", ".join(PARTS))
    for change in CHANGES:
        figures = [np.percentile(changes[(change.label, part)], 99) for part in PARTS]
        print(f"  {change.label:14s} " + "  ".join(f"{value:.4f}" for value in figures))


if __name__ == "__main__":
    main()
