"""Do the per-track frictions shrink the left-right gap? The slope of the labelled gap on the
predicted gap over the sigma set (frames the point head never saw), and split recall and false
alarms with the gap scaled about the tracks' mean by that slope and by fixed factors
(benchmarks/README.md, Friction per wheel track).

The point head is the linear one `make demo-tracks` trained before its hidden layer, on the columns that
target caches:

    make demo-tracks
    python benchmarks/track_gap_slope.py [--factors 1.2,1.3] [--sets tune,test-241,test-242,test-243]
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path

import numpy as np
import onnx
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "demo_model"))
from tracks_model import cached_columns

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.wheel_tracks import column_weights, track_columns
from siwnet.export.from_onnx import checkpoint_from_onnx
from siwnet.export.track_model import feature_map_shape
from siwnet.model_contract import TRACK_NAMES
from siwnet.training.track_head import TrackHeads, predict, train_point

TRACKS = Path("work/tracks")  # the Makefile's TRACKS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("models/siwnet-demo.onnx"))
    parser.add_argument("--calib", type=Path, default=Path("cameras/seeingthroughfog_stereo_left.yaml"))
    parser.add_argument("--factors", default="1.2,1.3", help="fixed gap factors to score beside the slope")
    parser.add_argument("--sets", default="test-241,test-242,test-243", help="sets under work/tracks to score")
    args = parser.parse_args()
    torch.set_num_threads(1)
    calibration = load_calibration(args.calib)
    model = onnx.load(str(args.model))
    sha = hashlib.sha256(args.model.read_bytes()).hexdigest()
    spans = track_columns(calibration, calibration.wheel_tracks)
    width = feature_map_shape(model)[1]
    weights = np.array([column_weights(spans[n], calibration.bev_size[0], width) for n in TRACK_NAMES])

    def columns(*names: str) -> tuple[np.ndarray, np.ndarray]:
        sets = [cached_columns(model, sha, TRACKS / n / "labels.csv", calibration, TRACKS / "cache") for n in names]
        return np.concatenate([c for c, _ in sets]), np.concatenate([t for _, t in sets])

    heads = TrackHeads.from_model(checkpoint_from_onnx(args.model).model(), weights)
    train_point(heads, *columns("train", "train2", "train3", "train4"), seed=0, balance=True, gap=1.0)
    friction, target = predict(heads, columns("sigma", "sigma2")[0])[0], columns("sigma", "sigma2")[1]
    predicted, labelled = friction[:, 0] - friction[:, 1], target[:, 0] - target[:, 1]
    slope = float((predicted * labelled).sum() / (predicted * predicted).sum())
    print(f"slope of the labelled gap on the predicted gap, sigma set ({len(target)} frames): {slope:.3f}")
    for name in args.sets.split(","):
        friction, target = columns(name)
        friction = predict(heads, friction)[0]
        labelled = np.abs(target[:, 0] - target[:, 1])
        split, uniform = labelled > 0.2, labelled <= 0.1
        cells = []
        for factor in (1.0, slope, *(float(f) for f in args.factors.split(","))):
            mean = friction.mean(axis=1, keepdims=True)
            scaled = np.clip(mean + factor * (friction - mean), 0.0, 1.0)
            gap = np.abs(scaled[:, 0] - scaled[:, 1])
            cells.append(
                f"x{factor:.3f} recall {np.mean(gap[split] > 0.2):.3f} false alarms {np.mean(gap[uniform] > 0.2):.3f}"
            )
        print(f"{name}: " + "; ".join(cells))


if __name__ == "__main__":
    main()
