"""`siwnet train-sigma`: a new sigma head on a model's frozen backbone (siwnet.training.sigma_head).

    siwnet train-sigma run/siwnet.pt --config train.yaml --data val.csv --calib cam.yaml -o sigma.pt

The config's `stage2` section gives the settings (epochs, lr, weight_decay, dropout,
friction_input) and, as `data`, the frames to learn from; --data overrides it; with
neither, the config's training frames (the paper's recipe). The model is a checkpoint or
a float ONNX model written by `siwnet export` (its weights are read back exactly).

With `stage2.degrade` (it needs the camera file) the head learns from each frame as it is
and from DEGRADED_VIEWS copies changed by the config's `augment.camera` settings before the
warp, a degradation among them with probability `p_degrade` (fog, low light, heavy blur,
drops, snow), each with the frame's true label: so the interval widens where the picture
degrades (siwnet.training.camera_augment).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from siwnet.calibration.calibration import FrameError
from siwnet.calibration.reading import load_calibration
from siwnet.export import ExportError
from siwnet.export.from_onnx import load_weights
from siwnet.labelled.bev_source import BevSource
from siwnet.labelled.labels import LabelsError, read_labels
from siwnet.runtime import frames
from siwnet.training.camera_augment import CameraAugment, RoiCrop, augment_crop
from siwnet.training.checkpoint import Checkpoint, CheckpointError, save_checkpoint
from siwnet.training.sigma_head import head_inputs, train_head, with_head
from siwnet.training.train_config import TrainConfig, TrainingError, load_config


DEGRADED_VIEWS = 2


def degraded_views(labels, calibration, camera: CameraAugment, seed: int):
    """(BEV, friction) of each frame as it is and of DEGRADED_VIEWS changed copies, frame by frame."""
    roi = RoiCrop(calibration)
    for index, frame in enumerate(labels.frames):
        try:
            crop = roi.cut(frames.decode_frame(frames.read_frame_bytes(frame.image)))
        except ValueError as error:
            raise FrameError(f"{frame.image} (labels line {frame.line}): {error}") from None
        yield roi.warp(crop), frame.friction
        for view in range(DEGRADED_VIEWS):
            changed = augment_crop(crop, roi, np.random.default_rng((seed, index, 100 + view)), camera, degrade=True)
            yield roi.warp(changed), frame.friction


def main(argv: list[str], prog: str = "siwnet train-sigma") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("model", help="checkpoint (.pt) or float ONNX model from `siwnet export`")
    parser.add_argument("--config", help="training YAML: its stage2 section (default: the paper's values)")
    parser.add_argument("--data", help="labels CSV of the frames to learn from (overrides stage2.data)")
    parser.add_argument("--calib", help="camera file: warp full frames to BEV (overrides the config)")
    parser.add_argument("-o", "--output", required=True, help="checkpoint to write")
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config) if args.config else TrainConfig()
        data = args.data or config.stage2.data or config.train
        if not data:
            raise TrainingError("no frames to learn from: give --data, stage2.data or train in --config")
        calib = args.calib or config.calib
        model_path = Path(args.model)
        checkpoint = load_weights(model_path)
        labels = read_labels(data)
        started = time.perf_counter()
        model = checkpoint.model()
        if config.stage2.degrade:
            if not calib:
                raise TrainingError("stage2.degrade changes the frames before the warp: give --calib")
            views = degraded_views(labels, load_calibration(calib), config.augment.camera, config.seed)
        else:
            source = BevSource(load_calibration(calib) if calib else None)
            views = ((source.load(f.image), f.friction) for f in labels.frames)
        chunks, targets = [], []
        while chunk := [view for _, view in zip(range(64), views)]:  # 64 BEVs in memory at a time
            chunks.append(head_inputs(model, [bev for bev, _ in chunk], checkpoint.mean, checkpoint.std))
            targets += [friction for _, friction in chunk]
        features, friction = (np.concatenate(part) for part in zip(*chunks))
        target = np.array(targets)
        print(f"{len(target)} frames of {data} through the frozen backbone ({time.perf_counter() - started:.0f} s)",
              flush=True)
        head = train_head(features, friction, target, config.stage2, seed=config.seed, batch_size=config.batch_size,
                          log=lambda line: print(line, flush=True))
        s2 = config.stage2
        trained_on = (f"{checkpoint.trained_on.split('; sigma head')[0]}; sigma head {s2.epochs} epochs TN-NLL "
                      f"Adam lr {s2.lr:g} on {Path(data).name} ({len(target)} frames, frozen backbone"
                      f"{', no f_hat input' if not s2.friction_input else ''}"
                      f"{f', each also in {DEGRADED_VIEWS} degraded copies' if s2.degrade else ''})")
        save_checkpoint(Checkpoint(with_head(model, head).state_dict(), checkpoint.mean, checkpoint.std, trained_on),
                        args.output)
    except (TrainingError, LabelsError, CheckpointError, ExportError, FrameError, ValueError, OSError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}")
    return 0
