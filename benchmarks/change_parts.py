"""Does a camera change move the friction through the picture's luma or its colour?

For each frame of a labelled set and each benign change of `siwnet robustness`: the model's
friction on the changed frame, on the frame with only the change's luma (Y of YCrCb, the
colour kept as it was), with only its colour (Cr, Cb; the luma kept), and on the changed
frame against the unchanged one with the colour of both blurred (sigma 4 px: is it the
colour's detail or the colour itself?). p99 |change of friction| against the unchanged frame
for each. Where the set has its `siwnet synth` metadata.jsonl: the BEV's mean |chroma| per
road state, as drawn and after JPEG q60 (how much colour tells the states apart, and how
much JPEG moves it).

    python benchmarks/change_parts.py MODEL LABELS_CSV CAMERA
"""

from __future__ import annotations

import argparse
import json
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
PARTS = ("whole", "luma only", "colour only", "colour blurred")
COLOUR_BLUR_PX = 4.0


def parts(frame: np.ndarray, changed: np.ndarray) -> list[np.ndarray]:
    """The changed frame, its luma alone, its colour alone, and the unchanged and changed
    frames with their colour blurred (the last two against each other)."""
    before, after = cv2.cvtColor(frame, cv2.COLOR_BGR2YCrCb), cv2.cvtColor(changed, cv2.COLOR_BGR2YCrCb)
    luma, colour = before.copy(), after.copy()
    luma[..., 0], colour[..., 0] = after[..., 0], before[..., 0]
    return [changed, *(cv2.cvtColor(p, cv2.COLOR_YCrCb2BGR) for p in (luma, colour))] + [
        blurred_colour(before),
        blurred_colour(after),
    ]


def blurred_colour(ycrcb: np.ndarray) -> np.ndarray:
    out = ycrcb.copy()
    out[..., 1:] = cv2.GaussianBlur(ycrcb[..., 1:], (0, 0), COLOUR_BLUR_PX)
    return cv2.cvtColor(out, cv2.COLOR_YCrCb2BGR)


def mean_chroma(bev: np.ndarray) -> float:
    return float(np.abs(cv2.cvtColor(bev, cv2.COLOR_BGR2YCrCb)[..., 1:].astype(np.float32) - 128.0).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("labels", help="labels CSV of the frames")
    parser.add_argument("camera")
    args = parser.parse_args()
    estimator = FrictionEstimator(args.model, calibration=args.camera)
    metadata = Path(args.labels).parent / "metadata.jsonl"
    states = (
        [json.loads(line)["road_state"] for line in metadata.read_text().splitlines()] if metadata.is_file() else []
    )
    changes: dict[tuple[str, str], list[float]] = {}
    chroma: dict[str, list[tuple[float, float]]] = {}
    for number, labelled in enumerate(read_labels(Path(args.labels)).frames):
        frame = frames.decode_frame(frames.read_frame_bytes(labelled.image))
        pictures = [frame]
        for change in CHANGES:
            rng = np.random.default_rng([number, len(pictures)])
            pictures += parts(frame, corruptions.corrupt(frame, change, rng))
        bevs = [estimator.warp(p).copy() for p in pictures]
        friction = estimator.estimate_bevs(np.stack(bevs)).friction
        for index, change in enumerate(CHANGES):
            first = 1 + 5 * index
            for offset, part in enumerate(PARTS[:3]):
                moved = abs(float(friction[first + offset]) - float(friction[0]))
                changes.setdefault((change.label, part), []).append(moved)
            moved = abs(float(friction[first + 4]) - float(friction[first + 3]))
            changes.setdefault((change.label, PARTS[3]), []).append(moved)
        if number < len(states):
            jpeg60 = 1 + 5 * CHANGES.index(Corruption("jpeg", 60))
            chroma.setdefault(states[number], []).append((mean_chroma(bevs[0]), mean_chroma(bevs[jpeg60])))
    print("p99 |change of friction|: " + ", ".join(PARTS))
    for change in CHANGES:
        figures = [np.percentile(changes[(change.label, part)], 99) for part in PARTS]
        print(f"  {change.label:14s} " + "  ".join(f"{value:.4f}" for value in figures))
    if chroma:
        print("the BEV's mean |chroma| (levels) per road state: as drawn, after JPEG q60, ratio")
        for state, pairs in sorted(chroma.items()):
            drawn, jpeg = np.mean(pairs, axis=0)
            print(f"  {state:6s} {len(pairs):3d} frames  {drawn:.2f}  {jpeg:.2f}  {jpeg / drawn:.3f}")


if __name__ == "__main__":
    main()
