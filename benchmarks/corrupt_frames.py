"""What damaged JPEG frames give: error rows, or ok rows how far from the clean frame's friction.

    python benchmarks/corrupt_frames.py [--mutations 100] [--seed 5] [--quick]

Takes the example frames (1920x1024, the bundled camera and int8 model) as written and
re-encoded with a restart marker after every MCU row, damages each --mutations times per
kind (one flipped bit, a cut, a cut with FF D9 appended, 1-8 inserted bytes, at a random
place) and runs every copy through the runtime's decode (strict libjpeg-turbo) and the
model. Counts per kind: error rows, ok rows with the clean frame's pixels, ok rows within
0.01 of the clean friction, and ok rows further off (the damage no decoder can see).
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
    """kind -> [errors, same pixels, within TOLERANCE, further off, largest difference x 1000]."""
    rng = random.Random(seed)
    clean = [estimator.decode(data) for data in frames]
    friction = [estimator.estimate(frame).friction for frame in clean]
    counts = {kind: [0, 0, 0, 0, 0] for kind in KINDS}
    for kind in KINDS:
        for index in range(mutations):
            which = index % len(frames)
            try:
                frame = estimator.decode(mutate(frames[which], kind, rng))
            except FrameError:
                counts[kind][0] += 1
                continue
            if frame.shape == clean[which].shape and np.array_equal(frame, clean[which]):
                counts[kind][1] += 1
                continue
            difference = abs(estimator.estimate(frame).friction - friction[which])
            counts[kind][2 if difference <= TOLERANCE else 3] += 1
            counts[kind][4] = max(counts[kind][4], round(difference * 1000))
    return counts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mutations", type=int, default=100, help="damaged copies per kind and frame set")
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="8 mutations per kind: checks the script")
    args = parser.parse_args()
    mutations = 8 if args.quick else args.mutations
    estimator = FrictionEstimator(DEFAULT_INT8_MODEL, DEFAULT_CAMERA, threads=2)
    written = [p.read_bytes() for p in sorted((REPO / "examples" / "frames").glob("*.jpg"))]
    restarts = [cv2.imencode(".jpg", cv2.imdecode(np.frombuffer(d, np.uint8), cv2.IMREAD_COLOR),
                             [cv2.IMWRITE_JPEG_QUALITY, 92, cv2.IMWRITE_JPEG_RST_INTERVAL, 1920 // 16])[1].tobytes()
                for d in written]
    print(f"{mutations} damaged copies per kind, seed {args.seed}, int8 model, bundled camera\n")
    print("| frames | damage | error rows | ok, same pixels | ok, within 0.01 | ok, further off | largest difference |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for label, frames in (("example frames", written), ("restart marker every MCU row", restarts)):
        for kind, (errors, same, close, far, largest) in tally(estimator, frames, mutations, args.seed).items():
            print(f"| {label} | {kind} | {errors} | {same} | {close} | {far} | {largest / 1000:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
