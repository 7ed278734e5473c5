"""Do the backbone's layer-3 features tell the tracks apart where layer 4's do not? A ridge probe.

    make demo-tracks     # draws the sets under work/tracks
    python benchmarks/track_layer_probe.py [--sets tune] [--penalties 10,100,1000]

Each wheel track's friction is fitted by ridge regression on that track's pooled features (the
feature maps averaged over rows, then over the track's BEV columns, as the track head pools
them), from layer 4 alone (512 channels, 11 columns: what the track head reads) and from layers
4 and 3 (256 more channels, 21 columns), on the point head's training sets; split recall, false
alarms and per-track MAE on the scored sets. A probe of what the features hold, not the bundled
head (benchmarks/README.md, Friction per wheel track).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.wheel_tracks import column_weights, track_columns
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.labels import read_labels
from siwnet.model_contract import INPUT_NAME, TRACK_NAMES
from siwnet.runtime.session import SessionSettings, open_session

TRACKS = Path("work/tracks")  # the Makefile's TRACKS
LAYERS = {"layer 3": "network/relu_6", "layer 4": "network/relu_8"}  # the last ReLU of each stage
TRAIN = ("train", "train2", "train3", "train4")


def columns(model: onnx.ModelProto, calibration, names: tuple[str, ...]) -> dict[str, dict[str, np.ndarray]]:
    """Per set: each layer's feature map averaged over its rows [N, C, W], and the tracks' labels [N, 2]."""
    probe = onnx.ModelProto()
    probe.CopyFrom(model)
    probe.graph.initializer.append(helper.make_tensor("probe/rows", TensorProto.INT64, [1], [2]))
    for layer, tensor in LAYERS.items():
        probe.graph.node.append(helper.make_node("ReduceMean", [tensor, "probe/rows"], [layer], keepdims=0))
        probe.graph.output.append(helper.make_tensor_value_info(layer, TensorProto.FLOAT, None))
    session = open_session(probe.SerializeToString(), SessionSettings(intra_op_threads=2))
    source = BevSource(calibration)
    out = {}
    for name in names:
        labels = read_labels(TRACKS / name / "labels.csv")
        runs = []
        for start in range(0, len(labels.frames), 8):
            bevs = np.stack([source.load(f.image) for f in labels.frames[start : start + 8]])
            runs.append(session.run(list(LAYERS), {INPUT_NAME: bevs}))
        out[name] = {layer: np.concatenate([run[k] for run in runs]) for k, layer in enumerate(LAYERS)}
        out[name]["target"] = np.array([[f.track_friction[t] for t in TRACK_NAMES] for f in labels.frames])
    return out


def track_features(sets: dict[str, np.ndarray], layers: tuple[str, ...], spans, bev_width: int) -> np.ndarray:
    """[N * 2, features]: each frame's two tracks as two samples."""
    pooled = []
    for layer in layers:
        maps = sets[layer]
        weights = np.array([column_weights(spans[n], bev_width, maps.shape[2]) for n in TRACK_NAMES])
        pooled.append(np.einsum("ncw,tw->ntc", maps, weights))
    features = np.concatenate(pooled, axis=2)
    return features.reshape(-1, features.shape[2])


def design(features: np.ndarray, mean: np.ndarray, spread: np.ndarray) -> np.ndarray:
    """Standardised features and a constant."""
    return np.c_[(features - mean) / spread, np.ones(len(features))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=Path("models/siwnet-demo.onnx"))
    parser.add_argument("--calib", type=Path, default=Path("cameras/seeingthroughfog_stereo_left.yaml"))
    parser.add_argument("--sets", default="tune", help="sets under work/tracks to score")
    parser.add_argument("--penalties", default="10,100,1000", help="ridge penalties to try")
    args = parser.parse_args()
    calibration = load_calibration(args.calib)
    spans = track_columns(calibration, calibration.wheel_tracks)
    scored = tuple(args.sets.split(","))
    data = columns(onnx.load(str(args.model)), calibration, TRAIN + scored)
    width = calibration.bev_size[0]
    for layers in (("layer 4",), ("layer 4", "layer 3")):
        x = np.concatenate([track_features(data[n], layers, spans, width) for n in TRAIN])
        y = np.concatenate([data[n]["target"].reshape(-1) for n in TRAIN])
        mean, spread = x.mean(0), x.std(0) + 1e-6
        z = design(x, mean, spread)
        for penalty in (float(p) for p in args.penalties.split(",")):
            weights = np.linalg.solve(z.T @ z + penalty * np.eye(z.shape[1]), z.T @ y)
            cells = []
            for name in scored:
                target = data[name]["target"]
                features = track_features(data[name], layers, spans, width)
                friction = np.clip(design(features, mean, spread) @ weights, 0, 1)
                friction = friction.reshape(-1, 2)
                labelled, gap = np.abs(target[:, 0] - target[:, 1]), np.abs(friction[:, 0] - friction[:, 1])
                cells.append(
                    f"{name}: recall {np.mean(gap[labelled > 0.2] > 0.2):.3f}, false alarms "
                    f"{np.mean(gap[labelled <= 0.1] > 0.2):.3f}, per-track MAE {np.abs(friction - target).mean():.4f}"
                )
            print(f"{' + '.join(layers)}, penalty {penalty:g}: " + "; ".join(cells))


if __name__ == "__main__":
    main()
