"""The bundled per-track model from the bundled fp32 model: `make demo-tracks`.

The fp32 model's backbone is frozen: each frame's feature-map columns are computed once
(with onnxruntime, the deployed graph) and cached, the shared track head trains on them
(point head on --train, sigma head on --sigma-set, frames the point head never saw), the
tracks' sigma scale is fitted split-conformally on --conformal-set, and the head is attached
to the fp32 model's own graph, whose whole-ROI outputs stay bit for bit (export/track_model.py).
--balance-friction weighs each friction tenth alike in the point head's loss (the rare wet tracks
beside dry ones) and --gap adds the error of the left-right difference that split detection reads;
--point-hidden gives the point head a hidden layer, trained from random weights for --point-epochs
(`make demo-tracks` uses all three). --anchor (a linear head only) holds the head near the
whole-ROI head's weights, and with --int8-model (an int8 model of the same fp32 model) both heads
also see each frame's columns from its int8 backbone and are held to agree on them: less drift
in the tracks' int8 model, at a cost in split recall (training/track_head.py; benchmarks/README.md,
int8 of the tracks model; neither is used by `make demo-tracks`).

    python demo_model/tracks_model.py --model models/siwnet-demo.onnx --calib CAMERA \\
        --train T/labels.csv [T2/labels.csv ...] --sigma-set S/labels.csv [...] --conformal-set C/labels.csv [...] \\
        [--balance-friction] [--gap G] [--point-hidden H --point-epochs E --point-frames-per-step F \\
        --point-weight-decay D] [--anchor A] [--int8-model models/siwnet-demo-int8.onnx] --cache DIR \\
        -o models/siwnet-demo-tracks.onnx
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import onnx
import torch

from siwnet.calibration.reading import load_calibration
from siwnet.calibration.wheel_tracks import column_weights, track_columns
from siwnet.export import ExportError
from siwnet.export.from_onnx import checkpoint_from_onnx
from siwnet.export.track_model import COLUMNS_OUTPUT, export_tracks_model, feature_map_shape, with_columns_output
from siwnet.labelled import metrics
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.labels import read_labels
from siwnet.model_contract import INPUT_NAME, TRACK_NAMES
from siwnet.runtime.session import SessionSettings, open_session
from siwnet.training.track_head import TrackHeads, predict, train_point, train_sigma


def cached_columns(
    model: onnx.ModelProto, model_sha: str, labels_csv: Path, calibration, cache: Path, batch_size: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """(columns [N, 512, W], per-track friction [N, tracks]) of a labelled set, cached per model and set."""
    labels = read_labels(labels_csv)
    if not labels.has_tracks:
        raise SystemExit(f"{labels_csv}: no grip_left,grip_right columns; draw it with `siwnet synth --split-scenes`")
    target = np.array([[f.track_friction[name] for name in TRACK_NAMES] for f in labels.frames])
    key = hashlib.sha256(f"{model_sha}:{labels_csv.resolve()}:{labels_csv.stat().st_mtime_ns}".encode()).hexdigest()
    path = cache / f"{labels_csv.parent.name}-{key[:16]}.npz"
    if path.is_file():
        with np.load(path) as stored:
            return stored["columns"], target
    session = open_session(with_columns_output(model).SerializeToString(), SessionSettings(intra_op_threads=2))
    source = BevSource(calibration)
    columns = []
    for start in range(0, len(labels.frames), batch_size):
        bevs = np.stack([source.load(f.image) for f in labels.frames[start : start + batch_size]])
        columns.append(session.run([COLUMNS_OUTPUT], {INPUT_NAME: bevs})[0].astype(np.float32))
    columns = np.concatenate(columns)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(path, columns=columns)
    return columns, target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="the fp32 contract model whose backbone is used")
    parser.add_argument("--calib", type=Path, required=True, help="camera file with wheel_tracks")
    parser.add_argument(
        "--train", type=Path, nargs="+", required=True, help="labels CSVs with grip_left,grip_right: the point head"
    )
    parser.add_argument("--sigma-set", type=Path, nargs="+", required=True, help="labels CSVs: the sigma head")
    parser.add_argument(
        "--conformal-set", type=Path, nargs="+", required=True, help="labels CSVs: the tracks' sigma scale"
    )
    parser.add_argument("--cache", type=Path, required=True, help="folder for the cached feature columns")
    parser.add_argument(
        "--balance-friction", action="store_true", help="point head: each friction tenth weighted as much"
    )
    parser.add_argument(
        "--gap", type=float, default=0.0, help="point head: weight of the error of the left-right difference"
    )
    parser.add_argument(
        "--anchor", type=float, default=0.0, help="point head: weight holding it near the whole-ROI head's weights"
    )
    parser.add_argument("--point-hidden", type=int, default=0, help="point head: hidden width (0: linear)")
    parser.add_argument("--point-epochs", type=int, default=50, help="point head: epochs")
    parser.add_argument("--point-frames-per-step", type=int, default=32, help="point head: frames per step")
    parser.add_argument("--point-weight-decay", type=float, default=1e-4, help="point head: Adam's weight decay")
    parser.add_argument("--int8-model", type=Path, help="int8 model of --model: heads held to agree on its columns")
    parser.add_argument("--point-consistency", type=float, default=50.0, help="weight of the friction agreement")
    parser.add_argument("--sigma-consistency", type=float, default=100.0, help="weight of the sigma agreement")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("-o", "--output", type=Path, required=True)
    args = parser.parse_args(argv)

    # The head's matrices are small: one thread trains them fastest, with no thread pool to wait for.
    torch.set_num_threads(1)
    calibration = load_calibration(args.calib)
    if calibration.wheel_tracks is None:
        print(f"{args.calib}: no wheel_tracks; add them with `siwnet calibrate tracks`", file=sys.stderr)
        return 2
    model = onnx.load(str(args.model))
    model_sha = hashlib.sha256(args.model.read_bytes()).hexdigest()
    spans = track_columns(calibration, calibration.wheel_tracks)
    _, width = feature_map_shape(model)
    weights = np.array([column_weights(spans[name], calibration.bev_size[0], width) for name in TRACK_NAMES])
    checkpoint = checkpoint_from_onnx(args.model)
    if args.point_hidden < 0 or args.point_epochs < 1 or args.point_frames_per_step < 1:
        print("--point-hidden must be 0 or more, --point-epochs and --point-frames-per-step 1 or more", file=sys.stderr)
        return 2
    if args.anchor and args.point_hidden:
        print("--anchor holds a linear point head near the whole-ROI head: leave out --point-hidden", file=sys.stderr)
        return 2
    heads = TrackHeads.from_model(checkpoint.model(), weights, hidden=args.point_hidden)

    def columns_of(
        paths: list[Path], of: onnx.ModelProto = model, sha: str = model_sha
    ) -> tuple[np.ndarray, np.ndarray]:
        sets = [cached_columns(of, sha, path, calibration, args.cache) for path in paths]
        return np.concatenate([c for c, _ in sets]), np.concatenate([t for _, t in sets])

    train_columns, train_target = columns_of(args.train)
    sigma_columns, sigma_target = columns_of(args.sigma_set)
    conformal_columns, conformal_target = columns_of(args.conformal_set)

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    train_int8 = sigma_int8 = None
    if args.int8_model is not None:
        int8 = onnx.load(str(args.int8_model))
        if int8.graph.input[0].name != INPUT_NAME or feature_map_shape(int8) != feature_map_shape(model):
            print(f"{args.int8_model}: not an int8 model of {args.model}", file=sys.stderr)
            return 2
        int8_sha = hashlib.sha256(args.int8_model.read_bytes()).hexdigest()
        train_int8 = columns_of(args.train, int8, int8_sha)[0]
        sigma_int8 = columns_of(args.sigma_set, int8, int8_sha)[0]
    train_point(
        heads,
        train_columns,
        train_target,
        epochs=args.point_epochs,
        weight_decay=args.point_weight_decay,
        frames_per_step=args.point_frames_per_step,
        seed=args.seed,
        log=log,
        quantised=train_int8,
        consistency=args.point_consistency,
        balance=args.balance_friction,
        gap=args.gap,
        anchor=args.anchor,
    )
    train_sigma(
        heads,
        sigma_columns,
        sigma_target,
        seed=args.seed,
        log=log,
        quantised=sigma_int8,
        consistency=args.sigma_consistency,
    )
    friction, sigma = predict(heads, conformal_columns)
    fitted = metrics.conformal_sigma_scale(conformal_target.ravel(), friction.ravel(), sigma.ravel())
    heads.sigma_scale = float(fitted.scale)
    trained_on = (
        f"track heads on {args.model.name}'s frozen backbone: point head {len(train_target)} synthetic frames "
        + (f"(hidden layer {args.point_hidden}, {args.point_epochs} epochs) " if args.point_hidden else "")
        + ("(friction-balanced) " if args.balance_friction else "")
        + (f"(gap weight {args.gap:g}) " if args.gap else "")
        + (f"(held near the whole-ROI head, weight {args.anchor:g}) " if args.anchor else "")
        + f"({', '.join(path.parent.name for path in args.train)}), "
        f"sigma head {len(sigma_target)} ({', '.join(path.parent.name for path in args.sigma_set)}), sigma "
        f"scale {fitted.scale:.4f} on {len(conformal_target)} "
        f"({', '.join(path.parent.name for path in args.conformal_set)})"
        + (
            ""
            if args.int8_model is None
            else f"; held to agree with {args.int8_model.name}'s columns (weights {args.point_consistency:g} "
            f"friction, {args.sigma_consistency:g} sigma)"
        )
    )
    parity = np.stack([BevSource(calibration).load(f.image) for f in read_labels(args.conformal_set[0]).frames[:8]])
    try:
        differences = export_tracks_model(args.model, heads, spans, trained_on, args.output, parity)
    except ExportError as error:
        print(f"tracks model: {error}", file=sys.stderr)
        return 1
    print(
        json.dumps(
            {
                "output": str(args.output),
                "sigma_scale": fitted.scale,
                "parity": {k: f"{v:.2e}" for k, v in differences.items()},
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
