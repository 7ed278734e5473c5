"""NV12 input against BGR: the friction of a model baked for each, fp32 and int8, run by siwnet-infer.

    python benchmarks/nv12_friction.py [FOLDER ...]   (default: examples/frames)

Each folder's frames (of the bundled camera; `siwnet synth --out DIR --seed S` makes fresh
ones in DIR/frames) run through `siwnet-infer` with the demo models baked for bgr and for
nv12 (`siwnet bake --input`), as a user runs them; the table gives, per model and folder,
the largest, the 99th percentile and the mean of |friction(nv12) - friction(bgr)|.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CAMERA = REPO / "examples" / "camera.yaml"
MODELS = {"fp32": REPO / "models" / "siwnet-demo.onnx", "int8": REPO / "models" / "siwnet-demo-int8.onnx"}
BIN = Path(sys.executable).parent


def friction(model: Path, folder: Path, out: Path) -> dict[str, float]:
    subprocess.run(
        [str(BIN / "siwnet-infer"), str(folder), "--model", str(model), "-o", str(out)], check=True, capture_output=True
    )
    with open(out, newline="") as file:
        rows = list(csv.DictReader(file))
    return {row["image"]: float(row["friction"]) for row in rows if row["status"] == "ok"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="*", type=Path, default=[REPO / "examples" / "frames"])
    args = parser.parse_args()
    print("| model | frames | NV12 - BGR friction, max | p99 | mean |\n| --- | --- | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory() as temporary:
        folder = Path(temporary)
        for model_name, model in MODELS.items():
            baked = {}
            for pixel_format in ("bgr", "nv12"):
                baked[pixel_format] = folder / f"{model_name}-{pixel_format}.onnx"
                subprocess.run(
                    [
                        str(BIN / "siwnet"),
                        "bake",
                        str(model),
                        "--calib",
                        str(CAMERA),
                        "--input",
                        pixel_format,
                        "-o",
                        str(baked[pixel_format]),
                    ],
                    check=True,
                    capture_output=True,
                )
            for frames in args.folders:
                bgr = friction(baked["bgr"], frames, folder / "bgr.csv")
                nv12 = friction(baked["nv12"], frames, folder / "nv12.csv")
                differences = np.array([abs(nv12[name] - bgr[name]) for name in bgr if name in nv12])
                print(
                    f"| {model_name} | {frames} ({len(differences)}) | {differences.max():.4f} | "
                    f"{np.percentile(differences, 99):.4f} | {differences.mean():.4f} |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
