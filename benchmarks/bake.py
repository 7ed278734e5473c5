"""A baked model (`siwnet bake`) against the two-step pipeline (BevWarp + the plain model).

    python benchmarks/bake.py [--random 200] [--rounds 5] [--runs 30] [--quick]

Accuracy, per warp mode (pinhole, lens distortion, each plain and anti-aliased): the
in-graph BEV against BevWarp.warp on the example frames and on --random random frames
(max difference, share of values that differ); friction, sigma and bounds of the baked
model against the two-step pipeline on the example frames (fp32 and int8); NV12 input
against BGR. The lens camera is the SeeingThroughFog camera before rectification (plumb_bob
k1 -0.567575), made here with `siwnet calibrate ground`.

Speed, batch 1, 2 intra-op threads: each configuration in its own process (two engines in
one process slow each other), the processes taking turns for --rounds rounds of --runs
frames; the figure is the median over rounds of each round's median.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
CAMERA = REPO / "examples" / "camera.yaml"
FRAMES = sorted((REPO / "examples" / "frames").glob("*.jpg"))
MODELS = {"fp32": REPO / "models" / "siwnet-demo.onnx", "int8": REPO / "models" / "siwnet-demo-int8.onnx"}
RAW_CAMERA_INFO = """image_width: 1920
image_height: 1024
camera_name: stereo_left_raw
camera_matrix: {rows: 3, cols: 3, data: [2612.86, 0.0, 966.525, 0.0, 2612.86, 508.297, 0.0, 0.0, 1.0]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [-0.567575, 0.0, 0.0, 0.0, 0.0]}
"""


def lens_camera(folder: Path) -> Path:
    (folder / "raw.yaml").write_text(RAW_CAMERA_INFO)
    out = folder / "lens.yaml"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "siwnet",
            "calibrate",
            "ground",
            "--intrinsics",
            str(folder / "raw.yaml"),
            "--height",
            "1.24",
            "--near",
            "6.5",
            "--far",
            "17.5",
            "--left",
            "2",
            "--right",
            "2",
            "-o",
            str(out),
            "--force",
        ],
        check=True,
        capture_output=True,
    )
    return out


def bake_file(folder: Path, model: Path, camera: Path, *extra: str) -> Path:
    out = folder / f"{camera.stem}-{model.stem}{''.join(extra).replace('-', '')}.onnx"
    subprocess.run(
        [sys.executable, "-m", "siwnet", "bake", str(model), "--calib", str(camera), "-o", str(out), *extra],
        check=True,
        capture_output=True,
    )
    return out


def accuracy(folder: Path, cameras: dict[str, Path], random_count: int) -> dict:
    from siwnet.calibration.reading import load_calibration
    from siwnet.calibration.warp import BevWarp
    from siwnet.export.bake import warp_model
    from siwnet.export.bev_gather import bev_gather
    from siwnet.runtime.estimator import FrictionEstimator
    from siwnet.runtime.session import open_session

    rng = np.random.default_rng(0)
    examples = [cv2.imread(str(p)) for p in FRAMES]
    report = {"warp": {}, "outputs": {}, "nv12": {}}
    for camera_name, camera in cameras.items():
        calibration = load_calibration(camera)
        for antialias in (False, True):
            tables = bev_gather(calibration, antialias)
            session = open_session(warp_model(tables, "bgr").SerializeToString())
            warp = BevWarp(calibration, antialias=antialias)
            worst, differing, values = 0, 0, 0
            for index in range(len(examples) + random_count):
                frame = examples[index] if index < len(examples) else rng.integers(0, 256, (1024, 1920, 3), np.uint8)
                difference = np.abs(
                    session.run(None, {"frame": frame[None]})[0][0].astype(int) - warp.warp(frame).astype(int)
                )
                worst, differing, values = (
                    max(worst, int(difference.max())),
                    differing + int((difference > 0).sum()),
                    values + difference.size,
                )
            report["warp"][tables.description] = {
                "frames": len(examples) + random_count,
                "max_difference": worst,
                "differing_share": differing / values,
            }
        for model_name, model in MODELS.items():
            baked = FrictionEstimator(bake_file(folder, model, camera), None)
            plain = FrictionEstimator(model, camera, decode="full")
            worst = {name: 0.0 for name in ("friction", "sigma", "lower", "upper")}
            for path in FRAMES:
                a, b = plain.estimate_file(path), baked.estimate_file(path)
                for name in worst:
                    worst[name] = max(worst[name], abs(float(getattr(a, name)) - float(getattr(b, name))))
            report["outputs"][f"{camera_name} {model_name}"] = worst
        bgr = FrictionEstimator(bake_file(folder, MODELS["fp32"], camera), None)
        nv12 = FrictionEstimator(bake_file(folder, MODELS["fp32"], camera, "--input", "nv12"), None)
        differences = [abs(bgr.estimate(f).friction - nv12.estimate(f).friction) for f in examples]
        report["nv12"][camera_name] = {"max": max(differences), "mean": statistics.mean(differences)}
    return report


WORKER = r"""
import json, sys, time
import cv2, numpy as np
from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.runtime.session import SessionSettings, open_session
kind, model, camera, frame_path, runs = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
frame = cv2.imread(frame_path)
settings = SessionSettings(intra_op_threads=2)
warp = BevWarp(load_calibration(camera))
if kind == "opencv-warp":
    step = lambda: warp.warp(frame)
elif kind == "graph-warp":
    from siwnet.export.bake import warp_model
    from siwnet.export.bev_gather import bev_gather
    session = open_session(warp_model(bev_gather(load_calibration(camera)), "bgr").SerializeToString(), settings)
    step = lambda: session.run(None, {"frame": frame[None]})
elif kind == "two-step":
    session = open_session(model, settings)
    step = lambda: session.run(None, {"bev": warp.warp(frame)[None]})
else:  # baked
    session = open_session(model, settings)
    step = lambda: session.run(None, {"frame": frame[None]})
for _ in range(5):
    step()
times = []
for _ in range(runs):
    start = time.perf_counter()
    step()
    times.append(time.perf_counter() - start)
print(json.dumps(sorted(times)[len(times) // 2] * 1e3))
"""


def speed(folder: Path, cameras: dict[str, Path], rounds: int, runs: int) -> dict:
    configurations = []
    for camera_name, camera in cameras.items():
        configurations += [
            (f"{camera_name} OpenCV warp", "opencv-warp", "-", camera),
            (f"{camera_name} in-graph warp", "graph-warp", "-", camera),
        ]
        for model_name, model in MODELS.items():
            configurations += [
                (f"{camera_name} {model_name} warp + model", "two-step", model, camera),
                (f"{camera_name} {model_name} baked", "baked", bake_file(folder, model, camera), camera),
            ]
    medians = {label: [] for label, *_ in configurations}
    for _ in range(rounds):
        for label, kind, model, camera in configurations:
            out = subprocess.run(
                [sys.executable, "-c", WORKER, kind, str(model), str(camera), str(FRAMES[2]), str(runs)],
                check=True,
                capture_output=True,
                text=True,
            )
            medians[label].append(json.loads(out.stdout))
    return {label: statistics.median(values) for label, values in medians.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=200, help="random frames per warp mode (default 200)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--quick", action="store_true", help="2 random frames, 1 round of 5 runs")
    parser.add_argument("--only", choices=("accuracy", "speed"), help="run one of the two parts")
    args = parser.parse_args()
    if args.quick:
        args.random, args.rounds, args.runs = 2, 1, 5
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        cameras = {"pinhole": CAMERA, "lens": lens_camera(folder)}
        started = time.time()
        report = accuracy(folder, cameras, args.random) if args.only != "speed" else None
        timing = speed(folder, cameras, args.rounds, args.runs) if args.only != "accuracy" else {}
    if report is not None:
        print_accuracy(report)
    if timing:
        print("\n| configuration (batch 1, 2 threads) | ms |\n| --- | --- |")
        for label, value in timing.items():
            print(f"| {label} | {value:.2f} |")
        print(
            "\n| camera | in-graph / OpenCV warp | fp32 baked / warp + model | int8 baked / warp + model |"
            "\n| --- | --- | --- | --- |"
        )
        for camera_name in cameras:
            ratios = [timing[f"{camera_name} in-graph warp"] / timing[f"{camera_name} OpenCV warp"]] + [
                timing[f"{camera_name} {m} baked"] / timing[f"{camera_name} {m} warp + model"] for m in MODELS
            ]
            print(f"| {camera_name} | " + " | ".join(f"{r:.2f}x" for r in ratios) + " |")
    print(f"\n({time.time() - started:.0f} s)")
    return 0


def print_accuracy(report: dict) -> None:
    print("| warp | frames | max difference | values that differ |\n| --- | --- | --- | --- |")
    for mode, row in report["warp"].items():
        print(f"| {mode} | {row['frames']} | {row['max_difference']} | {row['differing_share']:.4%} |")
    print("\n| camera, model | friction | sigma | lower | upper |\n| --- | --- | --- | --- | --- |")
    for name, row in report["outputs"].items():
        print(f"| {name} | " + " | ".join(f"{row[k]:.1e}" for k in ("friction", "sigma", "lower", "upper")) + " |")
    print("\n| camera | NV12 - BGR friction, max | mean |\n| --- | --- | --- |")
    for name, row in report["nv12"].items():
        print(f"| {name} | {row['max']:.4f} | {row['mean']:.4f} |")


if __name__ == "__main__":
    sys.exit(main())
