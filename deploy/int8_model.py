"""The int8 model of an fp32 SIWNet model through the int8 gate (needs the [train] extra):

    python deploy/int8_model.py [--model models/siwnet-demo.onnx] --frames DIR --held-out CSV_OR_DIR \\
        --calib examples/camera.yaml [--activations uint8|int8] -o OUT.onnx

Quantises the network of a model written by `siwnet export` (the bundled one by default,
whose checkpoint is not in the repository) as `siwnet export --quantize` would, with
activation ranges from the frames warped by the camera file, and writes it only when it
passes the export's int8 gate on the held-out frames (other frames of the same camera: at
least 200, every road state and lighting, which the metadata.jsonl of their `siwnet synth`
folder says) and its own self-test here. The gate's figures go into the model's metadata.
A per-track model (models/siwnet-demo-tracks.onnx) gets the same recipe on its network, its
track heads kept float, and the gate holds its track outputs to the same limits.
Exit codes: 0 written, 1 refused by the gate (drift), 2 bad input (frames, model, too few
or too narrow held-out frames).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import onnx

from siwnet.calibration.calibration import FrameError
from siwnet.calibration.reading import load_calibration
from siwnet.export.activation_frames import check_not_blank, load_frames
from siwnet.export.drift import HeldOutFramesError, check_held_out
from siwnet.export.onnx_export import save_model
from siwnet.export.quantize import ExportError, Recipe, pass_gate, requantize_contract_model
from siwnet.export.track_int8 import is_tracks_model, requantize_tracks_model

REPO = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(REPO / "models" / "siwnet-demo.onnx"), help="fp32 model")
    parser.add_argument("--frames", required=True, help="folder of frames for the activation ranges")
    parser.add_argument(
        "--held-out", required=True, help="labels CSV or folder of other frames of the camera, for the int8 gate"
    )
    parser.add_argument("--calib", required=True, help="their camera file")
    parser.add_argument("--activations", choices=("uint8", "int8"), default="uint8")
    parser.add_argument("-o", "--output", required=True)
    args = parser.parse_args(argv)
    try:
        calibration = load_calibration(args.calib)
        bevs = load_frames(args.frames, calibration)[0]
        check_not_blank(bevs, args.frames)
        held_out, friction, conditions = load_frames(args.held_out, calibration)
        check_held_out(len(held_out), conditions, args.held_out)  # before minutes of quantisation
    except (ExportError, FrameError, ValueError, OSError) as error:
        print(f"int8_model.py: {error}", file=sys.stderr)
        return 2
    try:
        fp32 = onnx.load(args.model)
        requantize = requantize_tracks_model if is_tracks_model(fp32) else requantize_contract_model
        model = requantize(fp32, bevs, Recipe(activations=args.activations))
    except (OSError, ValueError, ExportError) as error:  # onnx's cut errors are ValueErrors
        print(f"int8_model.py: {args.model}: {error}", file=sys.stderr)
        return 2
    try:
        drift = pass_gate(model, fp32, bevs, held_out, friction, conditions)
    except HeldOutFramesError as error:
        print(f"int8_model.py: {error}", file=sys.stderr)
        return 2
    except ExportError as error:
        print(f"int8_model.py: {error}", file=sys.stderr)
        return 1
    save_model(model, args.output)  # with the lowest IR version its opset needs
    print(
        f"wrote {args.output}: {args.activations} activations, ranges from {len(bevs)} frames of {args.frames}; "
        f"int8 gate passed, drift {drift.describe()}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
