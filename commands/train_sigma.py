"""`siwnet train-sigma`: a new sigma head on a model's frozen backbone (siwnet.training.sigma_head).

    siwnet train-sigma run/siwnet.pt --config train.yaml --data val.csv --calib cam.yaml -o sigma.pt

The config's `stage2` section gives the settings (epochs, lr, weight_decay, dropout,
friction_input) and, as `data`, the frames to learn from; --data overrides it; with
neither, the config's training frames (the paper's recipe). The model is a checkpoint or
a float ONNX model written by `siwnet export` (its weights are read back exactly).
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
from siwnet.training.checkpoint import Checkpoint, CheckpointError, save_checkpoint
from siwnet.training.sigma_head import head_inputs, train_head, with_head
from siwnet.training.train_config import TrainConfig, TrainingError, load_config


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
        source = BevSource(load_calibration(calib) if calib else None)
        started = time.perf_counter()
        model = checkpoint.model()
        chunks = [
            head_inputs(
                model,
                [source.load(f.image) for f in labels.frames[start : start + 64]],
                checkpoint.mean,
                checkpoint.std,
            )
            for start in range(0, len(labels.frames), 64)
        ]  # 64 BEVs in memory at a time
        features, friction = (np.concatenate(part) for part in zip(*chunks))
        target = np.array([frame.friction for frame in labels.frames])
        print(
            f"{len(target)} frames of {data} through the frozen backbone ({time.perf_counter() - started:.0f} s)",
            flush=True,
        )
        head = train_head(
            features,
            friction,
            target,
            config.stage2,
            seed=config.seed,
            batch_size=config.batch_size,
            log=lambda line: print(line, flush=True),
        )
        s2 = config.stage2
        trained_on = (
            f"{checkpoint.trained_on.split('; sigma head')[0]}; sigma head {s2.epochs} epochs TN-NLL "
            f"Adam lr {s2.lr:g} on {Path(data).name} ({len(target)} frames, frozen backbone"
            f"{', no f_hat input' if not s2.friction_input else ''})"
        )
        save_checkpoint(
            Checkpoint(with_head(model, head).state_dict(), checkpoint.mean, checkpoint.std, trained_on), args.output
        )
    except (TrainingError, LabelsError, CheckpointError, ExportError, FrameError, ValueError, OSError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}")
    return 0
