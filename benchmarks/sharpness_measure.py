"""How the frame checks' sharpness of the whole frame moves with each camera change: does it tell a
3 px blur from a clear frame, but not JPEG, exposure or a 1 px blur? (benchmarks/README.md,
Picture-quality bands).

The measure (siwnet.runtime.frame_checks.sharpness): at a 64 x 64 grid over the frame, the mean
absolute luma difference at 2 px over that at 8 px, across and down. Blur removes the short-step
detail first; the long step normalises for the scene's own texture. `--step` and `--reduction`
try other steps (in full-resolution pixels) on frames written as JPEG q95 and decoded at 1/2 or
1/4, as a reduced decode would give them.

    siwnet synth --out build/sharpness --count 120 --seed 65 --drive-frames 1
    python benchmarks/sharpness_measure.py build/sharpness/labels.csv [--step 4 --reduction 2]
    python benchmarks/sharpness_measure.py build/sharpness/labels.csv --cost examples/camera.yaml
"""

from __future__ import annotations

import argparse
import time

import cv2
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
REDUCED = {2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4}


def sharpness(frame: np.ndarray, step: int = frame_checks.SHARPNESS_STEP) -> float:
    """The frame checks' measure at `step` px over 4 x `step` px (theirs at the default step)."""
    height, width = frame.shape[:2]
    return frame_checks.sharpness(frame, frame_checks.sharpness_samples(width, height, step))


def cost(labels_path: str, camera: str, runs: int = 300) -> None:
    """Median ms of the measure and of the whole frame checks on the first frame, interleaved."""
    from siwnet.calibration.reading import load_calibration

    data = frames.read_frame_bytes(read_labels(labels_path).frames[0].image)
    frame = frames.decode_frame(data)
    checks = frame_checks.FrameChecks(load_calibration(camera))
    samples = frame_checks.sharpness_samples(frame.shape[1], frame.shape[0])
    times: dict[str, list[float]] = {"sharpness": [], "checks": []}
    for _ in range(runs):
        for name, step in (
            ("sharpness", lambda: frame_checks.sharpness(frame, samples)),
            ("checks", lambda: checks.check(frame, data)),
        ):
            start = time.perf_counter()
            step()
            times[name].append(1e3 * (time.perf_counter() - start))
    share = np.median(times["sharpness"]) / np.median(times["checks"])
    print(
        ", ".join(f"{name} {np.median(t):.3f} ms median" for name, t in times.items()) + f": {share:.0%} of the checks"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("labels", help="labels CSV of camera frames (siwnet synth)")
    parser.add_argument("--step", type=int, default=frame_checks.SHARPNESS_STEP, help="short step, full-size px")
    parser.add_argument("--reduction", type=int, default=1, choices=(1, *REDUCED), help="decode reduction")
    parser.add_argument("--cost", metavar="CAMERA", help="time the measure against the whole frame checks instead")
    args = parser.parse_args()
    if args.cost:
        return cost(args.labels, args.cost)
    if args.step % args.reduction:
        parser.error("--step must be a multiple of --reduction")
    labels = read_labels(args.labels)
    found: dict[str, list[float]] = {}
    for number, labelled in enumerate(labels.frames):
        frame = frames.decode_frame(frames.read_frame_bytes(labelled.image))
        for index, (kind, severity) in enumerate(CHANGES):
            rng = np.random.default_rng([65, number, index])
            changed = frame if kind == "clean" else corruptions.corrupt(frame, Corruption(kind, severity), rng)
            if args.reduction > 1:
                data = cv2.imencode(".jpg", changed, [cv2.IMWRITE_JPEG_QUALITY, 95])[1]
                changed = cv2.imdecode(data, REDUCED[args.reduction])
            found.setdefault(f"{kind} {severity:g}", []).append(sharpness(changed, args.step // args.reduction))
    print(f"{len(labels.frames)} frames, step {args.step} px at 1/{args.reduction}: min / p5 / median / p95 / max")
    for name, values in found.items():
        print(f"  {name}".ljust(18) + " / ".join(f"{v:.3f}" for v in np.percentile(values, [0, 5, 50, 95, 100])))


if __name__ == "__main__":
    main()
