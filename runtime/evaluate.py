"""`siwnet eval`: an ONNX model on a labelled set, scored as in the paper's Tables II-IV.

Runs through the deployment runtime (no PyTorch). Prints MAE, RMSE, mean interval score,
mean CRPS, coverage and mean width of the interval for SIWNet and for the static e90
baseline (point estimate +- the 90th percentile of absolute validation errors).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siwnet.calibration.calibration_file import CalibrationError, load_calibration
from siwnet.runtime import metrics
from siwnet.runtime.bev_source import BevSource
from siwnet.runtime.frames import FrameError
from siwnet.runtime.labels import Labels, LabelsError, read_labels
from siwnet.runtime.model_contract import OUTPUT_NAMES, ModelContract, ModelContractError, read_contract
from siwnet.runtime.estimator import open_model
from siwnet.runtime.session import ProviderError, SessionSettings


@dataclass
class Predictions:
    target: np.ndarray  # friction factors from the labels
    friction: np.ndarray
    sigma: np.ndarray  # after the model's sigma scale
    lower: np.ndarray
    upper: np.ndarray


class OnnxModel:
    """A contract-checked session that takes batches of BEVs."""

    def __init__(self, path: str | Path, threads: int = 2, provider: str = "cpu"):
        self.session = open_model(Path(path), SessionSettings(intra_op_threads=threads), provider)
        self.contract: ModelContract = read_contract(self.session, str(path))

    def run(self, bevs: np.ndarray) -> dict[str, np.ndarray]:
        outputs = self.session.run(list(OUTPUT_NAMES), {"bev": np.ascontiguousarray(bevs, np.uint8)})
        return {name: np.asarray(o, np.float64).reshape(-1) for name, o in zip(OUTPUT_NAMES, outputs)}


def predict(model: OnnxModel, labels: Labels, source: BevSource, batch_size: int = 8) -> Predictions:
    columns = {name: [] for name in OUTPUT_NAMES}
    frames = labels.frames
    for start in range(0, len(frames), batch_size):
        chosen = frames[start:start + batch_size]
        bevs = []
        for frame in chosen:
            try:
                bevs.append(source.load(frame.image))
            except (FrameError, ValueError) as error:
                raise FrameError(f"{labels.path} line {frame.line}: {frame.image}: {error}") from None
        for name, values in model.run(np.stack(bevs)).items():
            columns[name].append(values)
    target = np.array([f.friction for f in frames], dtype=np.float64)
    return Predictions(target, *(np.concatenate(columns[name]) for name in OUTPUT_NAMES))


def write_predictions(path: str | Path, labels: Labels, predictions: Predictions) -> None:
    """One row per frame, for analysis beyond the summary (e.g. sigma against occlusion)."""
    with open(path, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["image", "target", "friction", "sigma", "lower", "upper"])
        for frame, *values in zip(labels.frames, predictions.target, predictions.friction, predictions.sigma,
                                  predictions.lower, predictions.upper):
            writer.writerow([frame.image, *(f"{v:.6f}" for v in values)])


def evaluate(model_path, data_csv, calib=None, val_csv=None, threads: int = 2, predictions_csv=None) -> dict:
    """Scores of SIWNet and of the e90 baseline, as a JSON-ready dict."""
    model = OnnxModel(model_path, threads)
    contract = model.contract
    calibration = load_calibration(calib) if calib else None
    source = BevSource(calibration, contract.input_size)
    test_labels = read_labels(data_csv)
    test = predict(model, test_labels, source)
    if predictions_csv:
        write_predictions(predictions_csv, test_labels, test)
    level = contract.interval_level

    siwnet = metrics.score(test.target, test.friction, test.lower, test.upper, level, test.sigma)
    if val_csv:
        val = predict(model, read_labels(val_csv), source)
        half_width = metrics.e90_half_width(val.target, val.friction, level)
        e90_source = "validation set"
    else:
        half_width = metrics.e90_half_width(test.target, test.friction, level)
        e90_source = "test set itself (no --val given: optimistic)"
    lower, upper = metrics.e90_interval(test.friction, half_width)
    e90 = metrics.score(test.target, test.friction, lower, upper, level)

    # Coverage with the sigma the network predicts, before the model's sigma scale.
    unscaled = metrics.coverage_with_scale(test.target, test.friction, test.sigma / contract.sigma_scale, 1.0, level)
    return {
        "model": str(model_path),
        "data": str(data_csv),
        "frames": int(len(test.target)),
        "interval_level": level,
        "sigma_scale": contract.sigma_scale,
        "coverage_unscaled": unscaled,
        "mean_target_predictor_mae": float(np.mean(np.abs(test.target - test.target.mean()))),
        "e90_half_width": half_width,
        "e90_from": e90_source,
        "siwnet": siwnet.as_dict(),
        "e90": e90.as_dict(),
    }


def format_table(result: dict) -> str:
    level = int(round(result["interval_level"] * 100))
    rows = [("SIWNet", result["siwnet"]), (f"e{level} baseline", result["e90"])]
    header = f"{'method':<14} {'MAE':>7} {'RMSE':>7} {f'IS{level}':>7} {'CRPS':>7} {'cover':>7} {'width':>7}"
    lines = [f"{result['frames']} frames of {result['data']}", header, "-" * len(header)]
    for name, s in rows:
        crps = f"{s['crps']:7.4f}" if s["crps"] is not None else f"{'-':>7}"
        lines.append(f"{name:<14} {s['mae']:7.4f} {s['rmse']:7.4f} {s['interval_score']:7.4f} {crps} "
                     f"{s['coverage']:7.3f} {s['width']:7.4f}")
    lines.append(f"{level}% coverage with the network's own sigma: {result['coverage_unscaled']:.3f}; "
                 f"with the model's sigma scale {result['sigma_scale']:g}: {result['siwnet']['coverage']:.3f}")
    lines.append(f"e{level} half width {result['e90_half_width']:.4f}, from the {result['e90_from']}")
    lines.append(f"MAE of always predicting the test mean: {result['mean_target_predictor_mae']:.4f}")
    return "\n".join(lines)


def main(argv: list[str], prog: str = "siwnet eval") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="ONNX model (the model contract)")
    parser.add_argument("--data", required=True, help="labels CSV of the test set")
    parser.add_argument("--calib", help="camera file: warp full frames; without it images are already BEVs")
    parser.add_argument("--val", help="labels CSV of the validation set, for the e90 baseline's width")
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads (default 2)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--predictions", metavar="CSV", help="also write one row per frame to this CSV")
    args = parser.parse_args(argv)
    try:
        result = evaluate(args.model, args.data, args.calib, args.val, args.threads, args.predictions)
    except (ModelContractError, ProviderError, CalibrationError, LabelsError, FrameError, ValueError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0
