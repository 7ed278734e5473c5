"""The int8 model of an fp32 SIWNet model, for deploy/arm64_smoke.sh (needs the [train] extra):

    python deploy/int8_model.py [--model models/siwnet-demo.onnx] --frames examples/frames \\
        --calib examples/camera.yaml --activations int8 -o OUT.onnx

Quantises the network of a model written by `siwnet export` (the bundled one by default,
whose checkpoint is not in the repository) as `siwnet export --quantize` would, with
activation ranges from the frames warped by the camera file. No drift check here: that is
the smoke's own comparison with the fp32 model, on the kernels of the board it emulates.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
import onnx

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.warp import BevWarp
from siwnet.export.ir_version import lower_ir_version
from siwnet.export.quantize import ExportError, Recipe, requantize_contract_model

REPO = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(REPO / "models" / "siwnet-demo.onnx"), help="fp32 model")
    parser.add_argument("--frames", required=True, help="folder of frames for the activation ranges")
    parser.add_argument("--calib", required=True, help="their camera file")
    parser.add_argument("--activations", choices=("uint8", "int8"), default="int8")
    parser.add_argument("-o", "--output", required=True)
    args = parser.parse_args(argv)
    warp = BevWarp(load_calibration(args.calib))
    paths = sorted(p for p in Path(args.frames).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    if not paths:
        parser.error(f"no .jpg/.jpeg/.png frames in {args.frames}")
    frames = [cv2.imread(str(path), cv2.IMREAD_COLOR) for path in paths]
    unreadable = [str(path) for path, frame in zip(paths, frames) if frame is None]
    if unreadable:
        parser.error(f"cannot read {', '.join(unreadable)}")
    bevs = np.stack([warp.warp(frame) for frame in frames])
    try:
        model = requantize_contract_model(onnx.load(args.model), bevs, Recipe(activations=args.activations))
    except (OSError, ValueError, ExportError) as error:  # onnx's cut errors are ValueErrors
        print(f"int8_model.py: {args.model}: {error}", file=sys.stderr)
        return 2
    onnx.save(lower_ir_version(model), args.output)
    print(f"wrote {args.output}: {args.activations} activations, ranges from {len(paths)} frames of {args.frames}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
