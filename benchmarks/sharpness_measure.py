"""How a candidate sharpness measure of the whole frame moves with each camera change: is there a
measure that tells a 3 px blur from a clear frame, but not JPEG, exposure or a 1 px blur?
(benchmarks/README.md, Picture-quality bands).

The measure (siwnet.runtime.frame_checks.sharpness): at a 64 x 64 grid over the frame, the mean
absolute luma difference at 2 px over that at 8 px, across and down. Blur removes the short-step
detail first; the long step normalises for the scene's own texture.

    siwnet synth --out build/sharpness --count 120 --seed 65 --drive-frames 1
    python benchmarks/sharpness_measure.py build/sharpness/labels.csv
"""

from __future__ import annotations

import argparse

import numpy as np

from siwnet.labelled import corruptions
from siwnet.labelled.corruptions import Corruption
from siwnet.labelled.labels import read_labels
from siwnet.runtime import frame_checks, frames

CHANGES = [
    ("clean", 0.0),
    ("jpeg", 60),
    ("jpeg", 40),
    ("exposure", 0.9),
    ("noise", 3),
    ("blur", 1),
    ("blur", 2),
    ("blur", 3),
    ("motion", 5),
    ("fog", 0.6),
]


def sharpness(frame: np.ndarray) -> float:
    """The frame checks' sharpness of a full-resolution frame."""
    height, width = frame.shape[:2]
    return frame_checks.sharpness(frame, frame_checks.sharpness_samples(width, height))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("labels", help="labels CSV of camera frames (siwnet synth)")
    args = parser.parse_args()
    labels = read_labels(args.labels)
    found: dict[tuple[str, int], list[float]] = {}
    for number, labelled in enumerate(labels.frames):
        frame = frames.decode_frame(frames.read_frame_bytes(labelled.image))
        for index, (kind, severity) in enumerate(CHANGES):
            rng = np.random.default_rng([65, number, index])
            changed = frame if kind == "clean" else corruptions.corrupt(frame, Corruption(kind, severity), rng)
            found.setdefault(f"{kind} {severity:g}", []).append(sharpness(changed))
    print(f"{len(labels.frames)} frames: min / p5 / median / p95 / max")
    for name, values in found.items():
        print(f"  {name}".ljust(18) + " / ".join(f"{v:.3f}" for v in np.percentile(values, [0, 5, 50, 95, 100])))


if __name__ == "__main__":
    main()
