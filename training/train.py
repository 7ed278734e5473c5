"""The paper's two-stage training recipe (`siwnet train`), readable top to bottom.

Stage 1 trains the backbone and the point head with MSE. Stage 2 freezes them (eval mode,
so BatchNorm statistics stay put) and trains the PI head on the truncated-normal
likelihood, with dropout on the features. Every epoch ends with an atomic checkpoint;
`--resume` continues from it and reaches the same weights as an uninterrupted run,
because every random draw of an epoch is seeded from (seed, stage, epoch).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch

from siwnet.calibration.reading import load_calibration
from siwnet.labelled import truncnorm as tn  # the numpy math; `truncnorm` is its torch form
from siwnet.labelled.labels import read_labels
from siwnet.training import distributed, truncnorm
from siwnet.training.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from siwnet.training.data import BevDataset, channel_mean_std
from siwnet.training.loader import frame_batches
from siwnet.training.model import SIWNet
from siwnet.training.train_config import TrainConfig, as_dict

LAST = "last.pt"  # checkpoint after the latest epoch, with the state to resume from
FINAL = "siwnet.pt"  # the trained model


class TrainingError(RuntimeError):
    """Training cannot start or continue; str() is one line."""


def epoch_seed(seed: int, stage: int, epoch: int) -> int:
    return (seed * 1_000_003 + stage * 10_007 + epoch) % (2**31)


def batches(dataset: BevDataset, indices: np.ndarray, batch_size: int, mean, std, seed, augment):
    """Normalised NCHW batches and friction targets on the training device, augmented when `augment` is set."""
    where = distributed.placement()
    return frame_batches(dataset, indices, batch_size, mean, std, seed, augment, where.loader_workers, where.device)


@torch.no_grad()
def predict(model: SIWNet, dataset: BevDataset, mean, std, batch_size: int):
    model.eval()
    share = distributed.shard(len(dataset))  # under torchrun each process predicts its part of the set
    outputs = [model(x)[:2] for x, _ in batches(dataset, share, batch_size, mean, std, None, None)]
    friction = torch.cat([f for f, _ in outputs]) if outputs else torch.zeros(0)
    sigma = torch.cat([s for _, s in outputs]) if outputs else torch.zeros(0)
    return distributed.gather(friction, len(dataset)), distributed.gather(sigma, len(dataset))


def validate(model, dataset, mean, std, batch_size, stage) -> str:
    if dataset is None or len(dataset) == 0:
        return ""
    friction, sigma = predict(model, dataset, mean, std, batch_size)
    target = np.array([dataset.friction(i) for i in range(len(dataset))])
    text = f"val MAE {np.mean(np.abs(friction - target)):.4f}"
    if stage == 2:
        lower, upper = tn.hdi(friction.astype(np.float64), sigma.astype(np.float64), 0.9)
        covered = np.mean((target >= lower) & (target <= upper))
        nll = -np.mean(tn.log_likelihood(target, friction, sigma))
        text += f", val NLL {nll:.3f}, 90% coverage {covered:.3f}"
    return text


def epoch_batches(dataset, config, mean, std, stage: int, epoch: int):
    """This epoch's shuffled, augmented batches; shuffling, augmentation and dropout are
    all seeded from (seed, stage, epoch), so a resumed run draws the same numbers.
    Under torchrun: this process's share of the epoch, in batches of batch_size / processes."""
    seed = epoch_seed(config.seed, stage, epoch)
    order = distributed.epoch_order(len(dataset), np.random.default_rng(seed), epoch_seed(config.seed, stage, 0), epoch)
    torch.manual_seed(distributed.process_seed(seed))
    return batches(dataset, order, distributed.batch_size(config.batch_size), mean, std, seed, config.augment)


def descend(optimizer, loss: torch.Tensor) -> float:
    """One optimiser step on the loss; its value."""
    optimizer.zero_grad()
    distributed.backward_and_step(optimizer, loss)  # through the gradient scaler under --amp
    return loss.item()


def run_epoch_stage1(model, optimizer, dataset, config, mean, std, epoch) -> float:
    model.train()
    total, count = 0.0, 0
    for x, y in epoch_batches(dataset, config, mean, std, 1, epoch):
        friction, _, _ = model(x)
        total += descend(optimizer, torch.mean((friction - y) ** 2)) * len(y)
        count += len(y)
    return total / max(count, 1)


def run_epoch_stage2(model, optimizer, dataset, config, mean, std, epoch) -> float:
    model.eval()  # frozen backbone: BatchNorm uses its running statistics
    model.pi_head.train()  # dropout on the features
    total, count = 0.0, 0
    for x, y in epoch_batches(dataset, config, mean, std, 2, epoch):
        with torch.no_grad():
            features = model.features(x)
            friction = model.regressor(features).squeeze(1)
        sigma = model.pi_head(features, friction)
        total += descend(optimizer, truncnorm.nll_loss(y, friction, sigma)) * len(y)
        count += len(y)
    return total / max(count, 1)


def make_optimizers(model: SIWNet, config: TrainConfig):
    s1, s2 = config.stage1, config.stage2
    stage1 = torch.optim.SGD(model.point_parameters(), lr=s1.lr, momentum=s1.momentum, weight_decay=s1.weight_decay)
    schedule = torch.optim.lr_scheduler.StepLR(stage1, step_size=max(s1.step_epochs, 1), gamma=s1.gamma)
    stage2 = torch.optim.Adam(model.pi_parameters(), lr=s2.lr, weight_decay=s2.weight_decay)
    return stage1, schedule, stage2


def load_data(config: TrainConfig, retrain_on_train_val: bool):
    calibration = None
    if config.calib:
        calibration = load_calibration(config.calib)
    train_labels = read_labels(config.train)
    val_labels = read_labels(config.val) if config.val else None
    frames = list(train_labels.frames)
    if retrain_on_train_val:
        if val_labels is None:
            raise TrainingError("--retrain-on-train-val needs `val` in the config")
        frames += list(val_labels.frames)
    if not frames:
        raise TrainingError(f"{config.train}: no training rows")
    train = BevDataset(frames, calibration, cache=config.cache)
    val = BevDataset(list(val_labels.frames), calibration, cache=config.cache) if val_labels else None
    return train, val


def train(config: TrainConfig, resume: bool = False, retrain_on_train_val: bool = False, log=print) -> Path:
    """Run (or continue) both stages; returns the path of the final checkpoint."""
    out = Path(config.out)
    last = out / LAST
    train_set, val_set = load_data(config, retrain_on_train_val)
    if retrain_on_train_val:
        val_set = None  # nothing held out is left to validate on

    where = distributed.placement()
    if not where.is_main:
        log = _silent  # one process speaks and writes for the run
    distributed.batch_size(config.batch_size)  # refused before any work when it does not divide
    torch.manual_seed(config.seed)
    model = SIWNet(dropout=config.stage2.dropout).to(where.device)
    stage1_opt, schedule, stage2_opt = make_optimizers(model, config)
    stage, epoch, history = 1, 0, []
    settings = {**as_dict(config), "retrain_on_train_val": retrain_on_train_val}
    settings.pop("out")

    if resume and last.exists():
        state = load_checkpoint(last)
        extra = state.extra
        if int(extra.get("processes", 1)) != where.world_size:
            log(f"{last} was written by {extra.get('processes', 1)} process(es), this run has {where.world_size}: "
                "the rest of the run draws other batches than the uninterrupted run would")
        if extra.get("settings") != settings:
            raise TrainingError(f"{last}: was written with a different config; resume with the same one or a new `out`")
        model.load_state_dict(state.state_dict)
        stage1_opt.load_state_dict(extra["stage1_optimizer"])
        schedule.load_state_dict(extra["schedule"])
        stage2_opt.load_state_dict(extra["stage2_optimizer"])
        stage, epoch, history = int(extra["stage"]), int(extra["epoch"]), list(extra["history"])
        mean, std = state.mean, state.std
        log(f"resuming from {last}: stage {stage}, {epoch} epoch(s) done")
    else:
        if resume:
            log(f"nothing to resume in {out}; starting from scratch")
        mean, std = channel_mean_std(train_set)
        log(f"{len(train_set)} training frames, {len(val_set) if val_set else 0} validation frames; "
            f"mean {', '.join(f'{v:.4f}' for v in mean)}, std {', '.join(f'{v:.4f}' for v in std)} (RGB)")

    trained_on = config.trained_on or f"{Path(config.train).name}" + (
        f" + {Path(config.val).name}" if retrain_on_train_val else "")
    recipe = (f"; stage 1 {config.stage1.epochs} epochs MSE SGD lr {config.stage1.lr:g}, "
              f"stage 2 {config.stage2.epochs} epochs TN-NLL Adam lr {config.stage2.lr:g}")

    def save(path: Path, done: tuple[int, int] | None = None) -> None:
        """`done` = (stage, epochs finished in it): also store what --resume needs."""
        extra = {}
        if done is not None:
            extra = {
                "settings": settings, "stage": done[0], "epoch": done[1], "history": history,
                "stage1_optimizer": stage1_opt.state_dict(), "schedule": schedule.state_dict(),
                "stage2_optimizer": stage2_opt.state_dict(), "processes": where.world_size,
            }
        if not where.is_main:
            return
        save_checkpoint(Checkpoint(model.state_dict(), mean, std, trained_on + recipe, extra), path)

    plan = ((1, config.stage1.epochs, stage1_opt, run_epoch_stage1), (2, config.stage2.epochs, stage2_opt, run_epoch_stage2))
    for this_stage, epochs, optimizer, run_epoch in plan:
        if this_stage < stage:
            continue
        first = epoch if this_stage == stage else 0
        net = distributed.for_stage(model, this_stage)  # the model itself in one process on float32
        for e in range(first, epochs):
            started = time.perf_counter()
            loss = distributed.average(run_epoch(net, optimizer, train_set, config, mean, std, e))
            if not math.isfinite(loss):
                raise TrainingError(f"stage {this_stage} epoch {e + 1}: loss is {loss}; lower the learning rate")
            if this_stage == 1:
                schedule.step()
            history.append({"stage": this_stage, "epoch": e + 1, "loss": loss})
            report = validate(model, val_set, mean, std, config.batch_size, this_stage)
            log(f"stage {this_stage} epoch {e + 1}/{epochs}: {'MSE' if this_stage == 1 else 'NLL'} {loss:.4f}"
                f"{', ' + report if report else ''} ({time.perf_counter() - started:.0f} s)")
            save(last, done=(this_stage, e + 1))
        stage, epoch = this_stage + 1, 0
    final = out / FINAL
    save(final)
    log(f"wrote {final}")
    return final


def _silent(line: str) -> None:
    pass
