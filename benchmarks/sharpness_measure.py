"""How a candidate sharpness measure of the whole frame moves with each camera change: is there a
measure that tells a 3 px blur from a clear frame, but not JPEG, exposure or a 1 px blur?
(benchmarks/README.md, Picture-quality bands).

The measure: at a 64 x 64 grid over the frame (as the frame checks sample it), the mean absolute
luma difference at a short step over that at a step four times as long, horizontally and
vertically. Blur removes the short-step detail first; the long step normalises for the scene's
own texture.

    siwnet synth --out build/sharpness --count 120 --seed 65 --drive-frames 1
    python benchmarks/sharpness_measure.py build/sharpness/labels.csv [--steps 2,4]
"""

from __future__ import annotations

import argparse

import numpy as np

from siwnet.labelled import corruptions
from siwnet.labelled.corruptions import Corruption
from siwnet.labelled.labels import read_labels
from siwnet.runtime import frames

LUMA = np.array([0.114, 0.587, 0.299], np.float32)  # BGR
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


def sharpness(frame: np.ndarray, step: int, grid: int = 64) -> float:
    """Mean |luma difference| at `step` px over that at 4 * `step` px, at a grid x grid sample."""
    luma = frame.astype(np.float32) @ LUMA
    height, width = luma.shape
    far = 4 * step
    ys = np.linspace(0, height - far - 1, grid).astype(int)
    xs = np.linspace(0, width - far - 1, grid).astype(int)
    y, x = np.meshgrid(ys, xs, indexing="ij")
    centre = luma[y, x]

    def difference(d: int) -> float:
        return float((np.abs(luma[y, x + d] - centre) + np.abs(luma[y + d, x] - centre)).mean())

    return difference(step) / max(difference(far), 1e-3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("labels", help="labels CSV of camera frames (siwnet synth)")
    parser.add_argument("--steps", default="2,4", help="short steps in px, comma-separated")
    args = parser.parse_args()
    steps = [int(s) for s in args.steps.split(",")]
    labels = read_labels(args.labels)
    found: dict[tuple[str, int], list[float]] = {}
    for number, labelled in enumerate(labels.frames):
        frame = frames.decode_frame(frames.read_frame_bytes(labelled.image))
        for index, (kind, severity) in enumerate(CHANGES):
            rng = np.random.default_rng([65, number, index])
            changed = frame if kind == "clean" else corruptions.corrupt(frame, Corruption(kind, severity), rng)
            for step in steps:
                found.setdefault((f"{kind} {severity:g}", step), []).append(sharpness(changed, step))
    for step in steps:
        print(f"\nstep {step} px over {4 * step} px, {len(labels.frames)} frames: p5 / median / p95")
        for kind, severity in CHANGES:
            values = np.array(found[(f"{kind} {severity:g}", step)])
            p5, p50, p95 = np.percentile(values, [5, 50, 95])
            print(f"  {kind} {severity:g}".ljust(18) + f"{p5:.3f} / {p50:.3f} / {p95:.3f}")


if __name__ == "__main__":
    main()
