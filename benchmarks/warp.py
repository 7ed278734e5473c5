"""Per-frame cost and quality of the BEV warp, plain and anti-aliased, on 1 and 2 threads.

    python benchmarks/warp.py [--calib cameras/seeingthroughfog_stereo_left.yaml] [--runs 400]

Cost: milliseconds per 1920x1024 frame (the bundled camera) for the plain warp (one
bilinear sample per BEV pixel, through BevWarp's fixed-point remap tables), the
anti-aliased warp (sub-samples + box average), and, for context, cv2.warpPerspective
with the same homography (on x86 wheels, Intel IPP's code, which rounds otherwise). The modes are timed in turn, frame
after frame, so that load on the machine hits them alike; each figure is the median (and
90th percentile) of --runs calls per mode and thread count (cv2.setNumThreads).

Quality: PSNR of each mode against a 16x16 sub-sampled, box-averaged warp (the area
average of every BEV pixel's footprint) on a rendered road with 1 cm asphalt grain:
once as rendered (sharp) and once as a camera would deliver it (lens blur sigma 0.7 px,
JPEG quality 90). "near" is the BEV's bottom quarter, where the ROI is shrunk most.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from siwnet.calibration import geometry
from siwnet.calibration.ground_drawing import draw_ground_frame, road_texture
from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.cameras import DEFAULT_CAMERA


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(10 * np.log10(255.0**2 / np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)))


def road_frame(calibration) -> np.ndarray:
    mount = calibration.mount or {"height_m": 1.24, "pitch_deg": 0.0, "roll_deg": 0.0, "yaw_deg": 0.0}
    image_from_ground = geometry.image_from_ground(
        calibration.camera_matrix, mount["height_m"], mount["pitch_deg"], mount["roll_deg"], mount["yaw_deg"]
    )
    return draw_ground_frame(
        calibration.image_size,
        image_from_ground,
        road_texture(seed=0, x_far=60.0, half_width_m=12.0),
        calibration.camera_matrix,
        calibration.distortion_coefficients,
        supersample=3,
    )


def time_modes(modes: dict, frame: np.ndarray, runs: int, threads: int) -> dict[str, tuple[float, float]]:
    cv2.setNumThreads(threads)
    times = {name: [] for name in modes}
    for _ in range(10):  # warm-up: first calls allocate and spin up the thread pool
        for run in modes.values():
            run(frame)
    for _ in range(runs):
        for name, run in modes.items():
            start = time.perf_counter()
            run(frame)
            times[name].append(time.perf_counter() - start)
    return {
        name: (statistics.median(values) * 1e3, statistics.quantiles(values, n=10)[-1] * 1e3)
        for name, values in times.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calib", type=Path, default=Path(DEFAULT_CAMERA))
    parser.add_argument("--runs", type=int, default=400)
    args = parser.parse_args()

    calibration = load_calibration(args.calib)
    if calibration.camera_matrix is None:
        raise SystemExit("benchmarks/warp.py: the calibration needs a camera_matrix to render a road frame")
    frame = road_frame(calibration)
    plain = BevWarp(calibration)
    antialiased = BevWarp(calibration, antialias=True)
    # One step finer than the automatic sub-grid, to show what more sub-samples buy.
    finer = BevWarp(
        calibration, antialias=True, supersample=(antialiased.supersample[0] + 1, antialiased.supersample[1])
    )
    out = np.empty((calibration.bev_size[1], calibration.bev_size[0], 3), np.uint8)
    sx, sy = antialiased.supersample
    modes = {
        "plain": lambda f: plain.warp(f, out),
        f"anti-aliased {sx}x{sy}": lambda f: antialiased.warp(f, out),
        f"anti-aliased {sx + 1}x{sy}": lambda f: finer.warp(f, out),
        "cv2.warpPerspective": lambda f: cv2.warpPerspective(
            f, calibration.bev_from_image, calibration.bev_size, dst=out, flags=cv2.INTER_LINEAR
        ),
    }
    width, height = calibration.image_size
    print(
        f"calibration {args.calib}: {width}x{height} frame -> {calibration.bev_size[0]}x{calibration.bev_size[1]} BEV"
    )
    print(f"cost, ms per frame, median (p90) of {args.runs} runs per mode, modes interleaved:")
    results = {threads: time_modes(modes, frame, args.runs, threads) for threads in (1, 2)}
    print(f"  {'mode':<30}" + "".join(f"{f'{t} thread' + ('s' if t > 1 else ''):>18}" for t in results))
    for name in modes:
        cells = "".join(f"{f'{results[t][name][0]:.3f} ({results[t][name][1]:.3f})':>18}" for t in results)
        print(f"  {name:<30}{cells}")
    for threads, result in results.items():
        ratio = result[list(modes)[1]][0] / result["plain"][0]
        print(f"  anti-aliased / plain on {threads} thread{'s' if threads > 1 else ''}: {ratio:.1f}x")

    reference_warp = BevWarp(calibration, antialias=True, supersample=(16, 16))
    camera_like = cv2.imdecode(
        cv2.imencode(".jpg", cv2.GaussianBlur(frame, (0, 0), 0.7), [cv2.IMWRITE_JPEG_QUALITY, 90])[1], cv2.IMREAD_COLOR
    )
    near = slice(3 * calibration.bev_size[1] // 4, None)
    print("quality, PSNR dB against the 16x16 area average (whole BEV / near quarter):")
    for label, source in (("sharp render", frame), ("camera-like (blur 0.7 px, JPEG 90)", camera_like)):
        reference = reference_warp.warp(source)
        cells = []
        for name, warp in (("plain", plain), (f"anti-aliased {sx}x{sy}", antialiased), (f"{sx + 1}x{sy}", finer)):
            bev = warp.warp(source)
            cells.append(f"{name} {psnr(bev, reference):.1f} / {psnr(bev[near], reference[near]):.1f}")
        print(f"  {label:<36}" + "   ".join(cells))


if __name__ == "__main__":
    main()
