"""What damaged JPEG frames give: error rows, or ok rows how far from the clean frame's friction.

    python benchmarks/corrupt_frames.py [--mutations 100] [--seed 5 [6 ...]] [--quick]

Takes the example frames (1920x1024, the bundled camera and int8 model) as written and
re-encoded with a restart marker after every MCU row, damages each --mutations times per
kind (one flipped bit, a cut, a cut with FF D9 appended, 1-8 inserted bytes, at a random
place) and runs every copy through the runtime's decode (strict libjpeg-turbo) and the
model. Counts per kind: error rows (the decoder's, and the frame checks' for damage the
decoder let through: runtime/frame_checks.py), ok rows with the clean frame's pixels, ok
rows within 0.01 of the clean friction, and ok rows further off (the damage neither sees).
"""

from __future__ import annotations

import argparse
import random
from pathlib import Path

import cv2
import numpy as np

from siwnet.cameras import DEFAULT_CAMERA
from siwnet.models import DEFAULT_INT8_MODEL
from siwnet.runtime.estimator import FrictionEstimator
from siwnet.runtime.frame_checks import UnusableFrameError
from siwnet.runtime.frames import FrameError

REPO = Path(__file__).resolve().parent.parent
KINDS = ("bit flip", "truncation", "truncation + FF D9", "inserted bytes")
TOLERANCE = 0.01


def mutate(data: bytes, kind: str, rng: random.Random) -> bytes:
    position = rng.randrange(4, len(data) - 2)
    if kind == "bit flip":
        damaged = bytearray(data)
        damaged[position] ^= 1 << rng.randrange(8)
        return bytes(damaged)
    if kind == "truncation":
        return data[:position]
    if kind == "truncation + FF D9":
        return data[:position] + b"\xff\xd9"
    return data[:position] + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9))) + data[position:]


def tally(estimator: FrictionEstimator, frames: list[bytes], mutations: int, seed: int) -> dict[str, list[int]]:
    """kind -> [decoder errors, frame check errors, same pixels, within TOLERANCE, further off,
    largest difference x 1000 of the ok rows]."""
    rng = random.Random(seed)
    clean = [estimator.decode(data) for data in frames]
    friction = [estimator.estimate(frame).friction for frame in clean]
    counts = {kind: [0, 0, 0, 0, 0, 0] for kind in KINDS}
    for kind in KINDS:
        for index in range(mutations):
            which = index % len(frames)
            damaged = mutate(frames[which], kind, rng)
            try:
                frame = estimator.decode(damaged)
            except FrameError:
                counts[kind][0] += 1
                continue
            try:
                estimator.check(frame, damaged)
            except UnusableFrameError:
                counts[kind][1] += 1
                continue
            if frame.shape == clean[which].shape and np.array_equal(frame, clean[which]):
                counts[kind][2] += 1
                continue
            difference = abs(estimator.estimate(frame).friction - friction[which])
            counts[kind][3 if difference <= TOLERANCE else 4] += 1
            counts[kind][5] = max(counts[kind][5], round(difference * 1000))
    return counts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mutations", type=int, default=100, help="damaged copies per kind and frame set")
    parser.add_argument("--seed", type=int, nargs="+", default=[5], help="one run per seed (default 5)")
    parser.add_argument("--quick", action="store_true", help="8 mutations per kind: checks the script")
    args = parser.parse_args()
    mutations = 8 if args.quick else args.mutations
    estimator = FrictionEstimator(DEFAULT_INT8_MODEL, DEFAULT_CAMERA, threads=2)
    written = [p.read_bytes() for p in sorted((REPO / "examples" / "frames").glob("*.jpg"))]
    restarts = [
        cv2.imencode(
            ".jpg",
            cv2.imdecode(np.frombuffer(d, np.uint8), cv2.IMREAD_COLOR),
            [cv2.IMWRITE_JPEG_QUALITY, 92, cv2.IMWRITE_JPEG_RST_INTERVAL, 1920 // 16],
        )[1].tobytes()
        for d in written
    ]
    seeds = ", ".join(str(seed) for seed in args.seed)
    print(f"{mutations} damaged copies per kind and seed, seeds {seeds}, int8 model, bundled camera\n")
    print(
        "| frames | damage | decoder errors | frame check errors | ok, same pixels | ok, within 0.01 "
        "| ok, further off | largest difference |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for label, frames in (("example frames", written), ("restart marker every MCU row", restarts)):
        totals = {kind: [0, 0, 0, 0, 0, 0] for kind in KINDS}
        for seed in args.seed:
            for kind, counts in tally(estimator, frames, mutations, seed).items():
                totals[kind] = [a + b for a, b in zip(totals[kind][:5], counts[:5])] + [max(totals[kind][5], counts[5])]
        for kind, (errors, refused, same, close, far, largest) in totals.items():
            print(f"| {label} | {kind} | {errors} | {refused} | {same} | {close} | {far} | {largest / 1000:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
