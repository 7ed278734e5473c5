"""The int8 model on this CPU: drift from fp32 for each way of feeding the network's input to int8.

    siwnet synth --out work/i8/act --calib examples/camera.yaml --count 200 --seed 1
    siwnet synth --out work/i8/test --calib examples/camera.yaml --count 60 --seed 77 --drive-frames 1
    python benchmarks/int8_every_cpu.py --activation-frames work/i8/act/frames --frames work/i8/test/frames \\
        --calib examples/camera.yaml

Quantises the bundled fp32 model as the export does (requantize_contract_model) with the
normalised network input on the full 8-bit range, on its lower half (the earlier recipe),
and as pixel codes with the normalisation folded into the stem, whose weights are uint8
(U8U8, the export's recipe) or int8 (U8S8); prints for each the p99 |difference| from fp32 on
the test frames, as this CPU's int8 kernels compute it and as the QDQ graph defines it (every
optimisation off, so no int8 kernel runs): where the two differ, the kernels do not compute
the model's arithmetic.
Needs the [train] extra (onnx) for the quantisation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

from engine_report import cpu_features  # noqa: E402

from siwnet.calibration.reading import load_calibration  # noqa: E402
from siwnet.export.activation_frames import list_frames  # noqa: E402
from siwnet.export.quantize import Recipe, requantize_contract_model  # noqa: E402
from siwnet.labelled.bev_source import BevSource  # noqa: E402
from siwnet.models import DEFAULT_MODEL  # noqa: E402
from siwnet.runtime.machine import cpu_model  # noqa: E402

OUTPUTS = ("friction", "lower", "upper")


def bevs_of(folder: Path, source: BevSource) -> np.ndarray:
    return np.stack([source.load(path) for path in list_frames(folder)[0]])


def outputs(model: onnx.ModelProto, bevs: np.ndarray, kernels: bool = True) -> dict[str, np.ndarray]:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 2
    if not kernels:
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    session = ort.InferenceSession(model.SerializeToString(), options, providers=["CPUExecutionProvider"])
    return dict(zip(OUTPUTS, session.run(list(OUTPUTS), {"bev": bevs})))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_MODEL), help="fp32 contract model (default: the bundled one)")
    parser.add_argument("--activation-frames", type=Path, required=True, help="folder of frames for the ranges")
    parser.add_argument("--frames", type=Path, required=True, help="folder of test frames, not among those")
    parser.add_argument("--calib", required=True, help="the frames' camera calibration file")
    args = parser.parse_args()
    source = BevSource(load_calibration(args.calib))
    activation_bevs, test_bevs = bevs_of(args.activation_frames, source), bevs_of(args.frames, source)
    fp32 = onnx.load(args.model)
    reference = outputs(fp32, test_bevs)
    print(
        f"{cpu_model()} ({cpu_features()}); onnxruntime {ort.__version__}; {len(activation_bevs)} activation frames, "
        f"{len(test_bevs)} test frames"
    )
    print("| network input | activations | friction p99 (kernels / QDQ arithmetic) | lower p99 | upper p99 |")
    print("| --- | --- | --- | --- | --- |")
    schemes = {
        "8-bit normalised (full range)": {"pixel_stem": False},
        "7-bit normalised (lower half)": {"pixel_stem": False, "half_range_input": True},
        "pixel codes, U8S8 stem": {"stem_weights": "int8"},
        "pixel codes, U8U8 stem (the export's recipe)": {},
    }
    for scheme, options in schemes.items():
        for activations in ("uint8", "int8"):
            if activations == "int8" and "stem_weights" in options:
                continue  # S8S8 has int8 stem weights either way
            int8 = requantize_contract_model(fp32, activation_bevs, Recipe(activations=activations, **options))
            kernels, graph = outputs(int8, test_bevs), outputs(int8, test_bevs, kernels=False)
            p99 = {
                name: (
                    np.percentile(np.abs(kernels[name] - reference[name]), 99),
                    np.percentile(np.abs(graph[name] - reference[name]), 99),
                )
                for name in OUTPUTS
            }
            cells = " | ".join(f"{k:.4f} / {g:.4f}" for k, g in p99.values())
            print(f"| {scheme} | {activations} | {cells} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
