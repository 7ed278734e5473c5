"""`siwnet train`: the paper's two-stage recipe (see siwnet.training.train).

Also under `torchrun --nproc-per-node N siwnet train ...`: data-parallel, one process per
CPU share or GPU (siwnet.training.distributed, docs/training.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from siwnet.export import ExportError
from siwnet.export.from_onnx import load_weights
from siwnet.labelled.labels import LabelsError
from siwnet.training import distributed
from siwnet.training.checkpoint import Checkpoint, CheckpointError
from siwnet.training.train import train
from siwnet.training.train_config import TrainConfig, TrainingError, load_config


def initial_weights(path: str) -> Checkpoint | None:
    """The weights `init` names: a checkpoint, or a float ONNX model read back exactly (siwnet.export.from_onnx)."""
    if not path:
        return None
    try:
        return load_weights(Path(path))
    except ExportError as error:
        raise TrainingError(f"init: {error}") from None


def main(argv: list[str], prog: str = "siwnet train") -> int:
    parser = argparse.ArgumentParser(prog=prog, description="Train SIWNet with the paper's two-stage recipe.")
    parser.add_argument("--config", help="training YAML; every key has the paper's value as its default")
    parser.add_argument("--train", help="training labels CSV (overrides the config)")
    parser.add_argument("--val", help="validation labels CSV (overrides the config)")
    parser.add_argument("--calib", help="camera file: warp full frames to BEV (overrides the config)")
    parser.add_argument("--out", help="run folder for checkpoints (overrides the config)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument(
        "--retrain-on-train-val", action="store_true", help="final fit on train + validation (the paper's last step)"
    )
    parser.add_argument(
        "--device",
        choices=distributed.DEVICE_CHOICES,
        default="auto",
        help="auto: the CUDA device when there is one (under torchrun: the process's LOCAL_RANK), else the CPU",
    )
    parser.add_argument("--amp", action="store_true", help="mixed precision (float16 autocast, CUDA only)")
    parser.add_argument(
        "--loader-workers",
        type=int,
        default=0,
        help="data loader processes preparing batches (default 0: in the training process)",
    )
    args = parser.parse_args(argv)
    finished = False
    try:
        distributed.setup(args.device, args.amp, args.loader_workers)
        config = load_config(args.config) if args.config else TrainConfig()
        for name in ("train", "val", "calib", "out"):
            if getattr(args, name):
                setattr(config, name, getattr(args, name))
        if not config.train:
            raise TrainingError("no training data: give --train or `train` in --config")
        train(
            config,
            resume=args.resume,
            retrain_on_train_val=args.retrain_on_train_val,
            log=lambda line: print(line, flush=True),
            initial=initial_weights(config.init),
        )
        finished = True
    except (TrainingError, LabelsError, CheckpointError, ValueError) as error:
        where = distributed.placement()
        rank = f" [rank {where.rank} of {where.world_size}]" if where.distributed else ""
        print(f"{prog}{rank}: {error}", file=sys.stderr)
        return 2
    finally:
        distributed.teardown(finished)
    return 0
