"""`siwnet train`: the paper's two-stage recipe (see siwnet.training.train)."""

from __future__ import annotations

import argparse
import sys

from siwnet.labelled.labels import LabelsError
from siwnet.training.checkpoint import CheckpointError
from siwnet.training.train import TrainingError, train
from siwnet.training.train_config import ConfigError, TrainConfig, load_config


def main(argv: list[str], prog: str = "siwnet train") -> int:
    parser = argparse.ArgumentParser(prog=prog, description="Train SIWNet with the paper's two-stage recipe.")
    parser.add_argument("--config", help="training YAML; every key has the paper's value as its default")
    parser.add_argument("--train", help="training labels CSV (overrides the config)")
    parser.add_argument("--val", help="validation labels CSV (overrides the config)")
    parser.add_argument("--calib", help="camera file: warp full frames to BEV (overrides the config)")
    parser.add_argument("--out", help="run folder for checkpoints (overrides the config)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--retrain-on-train-val", action="store_true",
                        help="final fit on train + validation (the paper's last step)")
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config) if args.config else TrainConfig()
        for name in ("train", "val", "calib", "out"):
            if getattr(args, name):
                setattr(config, name, getattr(args, name))
        if not config.train:
            raise ConfigError("no training data: give --train or `train` in --config")
        train(config, resume=args.resume, retrain_on_train_val=args.retrain_on_train_val,
              log=lambda line: print(line, flush=True))
    except (ConfigError, LabelsError, CheckpointError, TrainingError, ValueError) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    return 0

