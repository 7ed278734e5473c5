"""The sigma head's inputs of a labelled set, computed once with a model's frozen backbone.

With the backbone frozen, what the sigma head sees of a frame (the 512 features and f_hat)
never changes, so a stage-2 variant trains in seconds on these arrays instead of running
the backbone every epoch. They come from the float ONNX model with the features tensor
(the input of the point head's Gemm) added as an output; frames are warped to BEV as in
training (siwnet.labelled.bev_source). Written as one .npz per labelled set, with each
frame's label, timestamp, drive and, for synthetic sets, the share of the ROI hidden.

    python demo_model/head_inputs.py MODEL.onnx LABELS.csv --calib CAMERA -o OUT.npz [--limit N]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort

from siwnet.calibration.reading import load_calibration
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.labels import read_labels

FEATURES_OUTPUT = "features"


def feature_session(model_path: str | os.PathLike, threads: int = 2) -> ort.InferenceSession:
    """The model with one more output: the 512 features the point and sigma heads read."""
    proto = onnx.load(str(model_path))
    point_head = next(
        n for n in proto.graph.node if n.op_type == "Gemm" and any(i.endswith("regressor.0.weight") for i in n.input)
    )
    proto.graph.node.append(onnx.helper.make_node("Identity", [point_head.input[0]], [FEATURES_OUTPUT]))
    proto.graph.output.append(onnx.helper.make_tensor_value_info(FEATURES_OUTPUT, onnx.TensorProto.FLOAT, None))
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    return ort.InferenceSession(proto.SerializeToString(), options, providers=["CPUExecutionProvider"])


def occlusion_of(labels_csv: Path) -> dict[str, float]:
    """Share of the ROI hidden per frame (realpath -> share), from a synthetic set's metadata."""
    metadata = labels_csv.parent / "metadata.jsonl"
    if not metadata.is_file():
        return {}
    rows = (json.loads(line) for line in metadata.read_text().splitlines())
    return {os.path.realpath(labels_csv.parent / r["image"]): float(r["occlusion"]) for r in rows}


def head_inputs(
    session, labels_csv, calibration=None, limit: int | None = None, seed: int = 0, batch_size: int = 8
) -> dict[str, np.ndarray]:
    labels = read_labels(labels_csv)
    frames = list(labels.frames)
    if limit is not None and limit < len(frames):  # a random subset, kept in label order
        keep = np.sort(np.random.default_rng(seed).choice(len(frames), limit, replace=False))
        frames = [frames[i] for i in keep]
    source = BevSource(calibration)
    occlusion = occlusion_of(Path(labels_csv))
    features, friction, sigma = [], [], []
    for start in range(0, len(frames), batch_size):
        bevs = np.stack([source.load(f.image) for f in frames[start : start + batch_size]])
        out = dict(zip([o.name for o in session.get_outputs()], session.run(None, {"bev": bevs})))
        features.append(out[FEATURES_OUTPUT])
        friction.append(out["friction"])
        sigma.append(out["sigma"])
    return {
        "features": np.concatenate(features).astype(np.float32),
        "friction": np.concatenate(friction).astype(np.float64),
        "sigma": np.concatenate(sigma).astype(np.float64),  # the model's own, its sigma scale included
        "target": np.array([f.friction for f in frames]),
        "timestamp": np.array([np.nan if f.timestamp is None else f.timestamp for f in frames]),
        "group": np.array([f.group or "" for f in frames]),
        "occlusion": np.array([occlusion.get(os.path.realpath(f.image), np.nan) for f in frames]),
        "image": np.array([str(f.image) for f in frames]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="float ONNX model from `siwnet export`")
    parser.add_argument("labels", help="labels CSV")
    parser.add_argument("--calib", help="camera file (full frames); else the images are BEVs")
    parser.add_argument("--limit", type=int, help="a random subset of this many frames")
    parser.add_argument("-o", "--output", type=Path, required=True)
    args = parser.parse_args()
    calibration = load_calibration(args.calib) if args.calib else None
    arrays = head_inputs(feature_session(args.model), args.labels, calibration, args.limit)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    np.savez(args.output, **arrays)
    print(f"{args.output}: {len(arrays['target'])} frames")


if __name__ == "__main__":
    main()
