"""Can the sky meter a synthetic frame's exposure, so the BEV could be divided by it?

For each frame of a `siwnet synth` set (its metadata.jsonl gives the drive's lighting and
camera exposure): the mean luma of the frame's top third (the sky on the bundled camera)
and of the whole frame, divided by the exposure; how much that ratio varies per lighting
(a good meter varies little, whatever the road); the BEV's brightness against it; and the share of BEV pixels that would
saturate if the BEV were brought to a reference level by the meter's gain.

    python benchmarks/exposure_meter.py DATA_FOLDER CAMERA [--frames 150] [--level 120]
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.runtime import frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path, help="a siwnet synth folder (metadata.jsonl and frames/)")
    parser.add_argument("camera", help="its camera file")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--level", type=float, default=120.0, help="the reference level the BEV is brought to")
    args = parser.parse_args()
    warp = BevWarp(load_calibration(args.camera))
    records = [json.loads(line) for line in (args.data / "metadata.jsonl").read_text().splitlines()][: args.frames]
    ratios: dict[tuple[str, str], list[float]] = defaultdict(list)
    saturated: dict[str, list[float]] = defaultdict(list)
    road: dict[str, list[float]] = defaultdict(list)
    for record in records:
        frame = frames.decode_frame(frames.read_frame_bytes(args.data / record["image"]))
        luma = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.float64)
        lighting, exposure = record["lighting"]["kind"], record["lighting"]["exposure"]
        sky = luma[: luma.shape[0] // 3].mean()
        ratios[("top third", lighting)].append(sky / exposure)
        ratios[("whole frame", lighting)].append(luma.mean() / exposure)
        bev = warp.warp(frame).astype(np.float32)
        road[lighting].append(float(bev.mean()) / sky)
        bev *= args.level / sky
        saturated[lighting].append(float((bev > 255).mean()))
    print("meter        lighting  frames  meter / exposure: mean  spread (sd / mean)")
    for (meter, lighting), values in sorted(ratios.items()):
        v = np.array(values)
        print(f"{meter:12s} {lighting:9s} {len(v):6d}  {v.mean():22.1f}  {v.std() / v.mean():.3f}")
    print(f"BEV mean over the top third's; share of BEV pixels saturated when brought to {args.level:g} by its gain")
    for lighting, values in sorted(saturated.items()):
        v = np.array(values)
        print(f"  {lighting:9s} {np.mean(road[lighting]):.2f}   mean {v.mean():.3f}  p95 {np.percentile(v, 95):.3f}")


if __name__ == "__main__":
    main()
