"""The int8 model of an fp32 SIWNet model, for deploy/arm64_smoke.sh (needs the [train] extra):

    python deploy/int8_model.py [--model models/siwnet-demo.onnx] --frames DIR --held-out DIR \\
        --calib examples/camera.yaml [--activations uint8|int8] -o OUT.onnx

Quantises the network of a model written by `siwnet export` (the bundled one by default,
whose checkpoint is not in the repository) as `siwnet export --quantize` would, with
activation ranges from the frames warped by the camera file, and writes it only when it
keeps the export's drift limits on the held-out frames (other frames of the same camera)
and passes its own self-test here, as `siwnet export --quantize` does.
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
from siwnet.export.activation_frames import list_frames
from siwnet.export.drift import measure_drift
from siwnet.export.onnx_export import save_model
from siwnet.export.quantize import ExportError, Recipe, requantize_contract_model

REPO = Path(__file__).resolve().parent.parent


def warped_frames(folder: str, warp: BevWarp) -> np.ndarray:
    """The BEVs of every distinct frame in a folder (ValueError naming what is wrong)."""
    try:
        paths = list_frames(folder)[0]
    except ExportError as error:
        raise ValueError(str(error)) from None
    frames = [cv2.imread(str(path), cv2.IMREAD_COLOR) for path in paths]
    unreadable = [str(path) for path, frame in zip(paths, frames) if frame is None]
    if unreadable:
        raise ValueError(f"cannot read {', '.join(unreadable)}")
    return np.stack([warp.warp(frame) for frame in frames])


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(REPO / "models" / "siwnet-demo.onnx"), help="fp32 model")
    parser.add_argument("--frames", required=True, help="folder of frames for the activation ranges")
    parser.add_argument("--held-out", required=True, help="folder of other frames of the camera, for the drift check")
    parser.add_argument("--calib", required=True, help="their camera file")
    parser.add_argument("--activations", choices=("uint8", "int8"), default="uint8")
    parser.add_argument("-o", "--output", required=True)
    args = parser.parse_args(argv)
    warp = BevWarp(load_calibration(args.calib))
    try:
        bevs, held_out = (warped_frames(folder, warp) for folder in (args.frames, args.held_out))
    except ValueError as error:
        parser.error(str(error))
    try:
        fp32 = onnx.load(args.model)
        model = requantize_contract_model(fp32, bevs, Recipe(activations=args.activations))
    except (OSError, ValueError, ExportError) as error:  # onnx's cut errors are ValueErrors
        print(f"int8_model.py: {args.model}: {error}", file=sys.stderr)
        return 2
    drift = measure_drift(fp32, model, held_out)
    if not drift.ok:
        print(f"int8_model.py: the int8 model drifts from fp32, not written: {drift.describe()}", file=sys.stderr)
        return 1
    save_model(model, args.output)  # with the lowest IR version its opset needs
    print(f"wrote {args.output}: {args.activations} activations, ranges from {len(bevs)} frames of {args.frames}; "
          f"drift {drift.describe()}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
