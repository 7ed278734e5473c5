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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from siwnet.calibration.reading import load_calibration
from siwnet.labelled.labels import read_labels
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.runtime import truncnorm as tn  # the numpy maths; `truncnorm` is its torch form
from siwnet.training import distributed, truncnorm
from siwnet.training.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from siwnet.training.data import BevDataset, channel_mean_std
from siwnet.training.loader import frame_batches
from siwnet.training.model import SIWNet
from siwnet.training.train_config import TrainConfig, TrainingError, as_dict

LAST = "last.pt"  # checkpoint after the latest epoch, with the state to resume from
FINAL = "siwnet.pt"  # the trained model


def epoch_seed(seed: int, stage: int, epoch: int) -> int:
    return (seed * 1_000_003 + stage * 10_007 + epoch) % (2**31)


def batches(
    dataset: BevDataset, indices: np.ndarray, batch_size: int, mean, std, seed, augment, degrade=False, views=1
):
    """Normalised NCHW batches and friction targets on the training device, augmented when `augment` is set."""
    where = distributed.placement()
    return frame_batches(
        dataset, indices, batch_size, mean, std, seed, augment, where.loader_workers, where.device, degrade, views
    )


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
        lower, upper = tn.hdi(friction.astype(np.float64), sigma.astype(np.float64), DEFAULT_INTERVAL_LEVEL)
        covered = np.mean((target >= lower) & (target <= upper))
        nll = -np.mean(tn.log_likelihood(target, friction, sigma))
        text += f", val NLL {nll:.3f}, {DEFAULT_INTERVAL_LEVEL:.0%} coverage {covered:.3f}"
    return text


def epoch_batches(dataset, config, mean, std, stage: int, epoch: int):
    """This epoch's shuffled, augmented batches; shuffling, augmentation and dropout are
    all seeded from (seed, stage, epoch), so a resumed run draws the same numbers.
    Under torchrun: this process's share of the epoch, in batches of batch_size / processes."""
    seed = epoch_seed(config.seed, stage, epoch)
    order = distributed.epoch_order(len(dataset), np.random.default_rng(seed), epoch_seed(config.seed, stage, 0), epoch)
    torch.manual_seed(distributed.process_seed(seed))
    degrade = stage == 2 and config.stage2.degrade  # the sigma head learns from degraded frames
    views = 2 if stage == 1 and config.stage1.consistency > 0 else 1
    return batches(
        dataset, order, distributed.batch_size(config.batch_size), mean, std, seed, config.augment, degrade, views
    )


def descend(optimizer, loss: torch.Tensor) -> float:
    """One optimiser step on the loss; its value."""
    optimizer.zero_grad()
    distributed.backward_and_step(optimizer, loss)  # through the gradient scaler under --amp
    return loss.item()


def run_epoch_stage1(model, optimizer, dataset, config, mean, std, epoch) -> float:
    model.train()
    if config.stage1.freeze_batch_norm:
        for module in model.modules():
            if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
                module.eval()  # running statistics stay; the affine weights still learn
    total, count = 0.0, 0
    for x, y in epoch_batches(dataset, config, mean, std, 1, epoch):
        if x.dim() == 5:  # two views of each frame: MSE on both, plus the consistency term between them
            friction = model(x.flatten(0, 1))[0].view(len(y), 2)
            loss = torch.mean((friction - y[:, None]) ** 2)
            loss = loss + config.stage1.consistency * torch.mean((friction[:, 0] - friction[:, 1]) ** 2)
        else:
            friction, _, _ = model(x)
            loss = torch.mean((friction - y) ** 2)
        total += descend(optimizer, loss) * len(y)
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
            raise TrainingError("retraining on train + val needs `val` in the config")
        frames += list(val_labels.frames)
    if not frames:
        raise TrainingError(f"{config.train}: no training rows")
    camera = config.augment.camera.enabled
    if camera and calibration is None:
        raise TrainingError("augment.camera changes the frame before the warp: give the camera file (`calib`)")
    train = BevDataset(frames, calibration, cache=config.cache, crops=camera)
    val = BevDataset(list(val_labels.frames), calibration, cache=config.cache) if val_labels else None
    return train, val


@dataclass
class Run:
    """A training run's model, optimisers and progress: what its checkpoints store."""

    model: SIWNet
    stage1_opt: torch.optim.Optimizer
    schedule: torch.optim.lr_scheduler.StepLR
    stage2_opt: torch.optim.Optimizer
    train_set: BevDataset
    val_set: BevDataset | None
    settings: dict  # the config as run: --resume refuses a checkpoint written with other settings
    described: str  # what the model was trained on and how, recorded in every checkpoint
    mean: tuple = ()  # the normalisation per RGB channel
    std: tuple = ()
    stage: int = 1  # the stage to continue in
    epoch: int = 0  # epochs finished in that stage
    history: list = field(default_factory=list)


def train(
    config: TrainConfig,
    resume: bool = False,
    retrain_on_train_val: bool = False,
    log=print,
    initial: Checkpoint | None = None,
) -> Path:
    """Run (or continue) both stages; returns the path of the final checkpoint.

    initial: the weights of `config.init`, where the caller has read them (an ONNX model's)."""
    out = Path(config.out)
    last = out / LAST
    run = set_up(config, retrain_on_train_val, initial)
    if not distributed.placement().is_main:
        log = _silent  # one process speaks and writes for the run
    if resume and last.exists():
        resume_from(run, last, log)
    else:
        if resume:
            log(f"nothing to resume in {out}; starting from scratch")
        start_fresh(run, log, initial)
    train_stages(run, config, last, log)
    final = out / FINAL
    save(run, final)
    log(f"wrote {final}")
    return final


def set_up(config: TrainConfig, retrain_on_train_val: bool, initial: Checkpoint | None = None) -> Run:
    """The data, and the model on the training device with its optimisers, before the first epoch."""
    train_set, val_set = load_data(config, retrain_on_train_val)
    if retrain_on_train_val:
        val_set = None  # nothing held out is left to validate on
    distributed.batch_size(config.batch_size)  # refused before any work when it does not divide
    torch.manual_seed(config.seed)
    model = SIWNet(dropout=config.stage2.dropout)
    if config.init:
        model.load_state_dict(initial_weights(config.init, initial).state_dict)
    model = model.to(distributed.placement().device)
    settings = {**as_dict(config), "retrain_on_train_val": retrain_on_train_val}
    settings.pop("out")
    return Run(
        model, *make_optimizers(model, config), train_set, val_set, settings, describe(config, retrain_on_train_val)
    )


def initial_weights(path: str, initial: Checkpoint | None = None) -> Checkpoint:
    """The weights a fine-tuning run starts from: `initial` where the caller read them (`siwnet train`
    reads a float ONNX model back with siwnet.export.from_onnx), else the checkpoint file at `path`."""
    if initial is not None:
        return initial
    if path.endswith(".onnx"):
        raise TrainingError(
            f"init: {path} is an ONNX model; `siwnet train` reads its weights back, or give a checkpoint"
        )
    return load_checkpoint(path)


def describe(config: TrainConfig, retrain_on_train_val: bool) -> str:
    """What the model is trained on and the recipe, in a line for its checkpoints."""
    trained_on = config.trained_on or f"{Path(config.train).name}" + (
        f" + {Path(config.val).name}" if retrain_on_train_val else ""
    )
    camera = config.augment.camera
    recipe = (f"; fine-tuned from {Path(config.init).name}" if config.init else "") + (
        f"; stage 1 {config.stage1.epochs} epochs MSE SGD lr {config.stage1.lr:g}, "
        f"stage 2 {config.stage2.epochs} epochs TN-NLL Adam lr {config.stage2.lr:g}"
    )
    if camera.enabled:
        recipe += "; camera augmentations before the warp (JPEG, exposure, gamma, noise, blur, shake)"
    if config.stage1.consistency > 0:
        recipe += f", consistency {config.stage1.consistency:g}"
    if config.stage2.degrade:
        recipe += "; stage 2 on degraded frames (fog, low light, blur, drops, snow)"
    return trained_on + recipe


def resume_from(run: Run, last: Path, log) -> None:
    """Continue where the checkpoint `last` left off: weights, optimisers, progress, normalisation.

    Refused when it was written with other settings; a different process count only warns.
    """
    state = load_checkpoint(last)
    extra = state.extra
    world_size = distributed.placement().world_size
    if int(extra.get("processes", 1)) != world_size:
        log(
            f"{last} was written by {extra.get('processes', 1)} process(es), this run has {world_size}: "
            "the rest of the run draws other batches than the uninterrupted run would"
        )
    if extra.get("settings") != run.settings:
        raise TrainingError(f"{last}: was written with a different config; resume with the same one or a new `out`")
    run.model.load_state_dict(state.state_dict)
    run.stage1_opt.load_state_dict(extra["stage1_optimizer"])
    run.schedule.load_state_dict(extra["schedule"])
    run.stage2_opt.load_state_dict(extra["stage2_optimizer"])
    run.stage, run.epoch, run.history = int(extra["stage"]), int(extra["epoch"]), list(extra["history"])
    run.mean, run.std = state.mean, state.std
    log(f"resuming from {last}: stage {run.stage}, {run.epoch} epoch(s) done")


def start_fresh(run: Run, log, initial: Checkpoint | None = None) -> None:
    """A run from its first epoch: the normalisation is the training set's (a fine-tune keeps its model's)."""
    if run.settings.get("init"):  # the weights were trained for their own normalisation
        start = initial_weights(run.settings["init"], initial)
        run.mean, run.std = start.mean, start.std
    else:
        run.mean, run.std = channel_mean_std(run.train_set)
    log(
        f"{len(run.train_set)} training frames, {len(run.val_set) if run.val_set else 0} validation frames; "
        f"mean {', '.join(f'{v:.4f}' for v in run.mean)}, std {', '.join(f'{v:.4f}' for v in run.std)} (RGB)"
    )


def save(run: Run, path: Path, done: tuple[int, int] | None = None) -> None:
    """Write the model and its normalisation to `path` (the main process only).

    `done` = (stage, epochs finished in it): also store what --resume needs.
    """
    extra = {}
    if done is not None:
        extra = {
            "settings": run.settings,
            "stage": done[0],
            "epoch": done[1],
            "history": run.history,
            "stage1_optimizer": run.stage1_opt.state_dict(),
            "schedule": run.schedule.state_dict(),
            "stage2_optimizer": run.stage2_opt.state_dict(),
            "processes": distributed.placement().world_size,
        }
    if not distributed.placement().is_main:
        return
    save_checkpoint(Checkpoint(run.model.state_dict(), run.mean, run.std, run.described, extra), path)


def train_stages(run: Run, config: TrainConfig, last: Path, log) -> None:
    """The epochs left of both stages; each ends with a checkpoint at `last` that --resume continues from."""
    plan = (
        (1, config.stage1.epochs, run.stage1_opt, run_epoch_stage1),
        (2, config.stage2.epochs, run.stage2_opt, run_epoch_stage2),
    )
    for stage, epochs, optimizer, run_epoch in plan:
        if stage < run.stage:
            continue
        first = run.epoch if stage == run.stage else 0
        net = distributed.for_stage(run.model, stage)  # the model itself in one process on float32
        for e in range(first, epochs):
            started = time.perf_counter()
            loss = distributed.average(run_epoch(net, optimizer, run.train_set, config, run.mean, run.std, e))
            if not math.isfinite(loss):
                raise TrainingError(f"stage {stage} epoch {e + 1}: loss is {loss}; lower the learning rate")
            if stage == 1:
                run.schedule.step()
            run.history.append({"stage": stage, "epoch": e + 1, "loss": loss})
            report = validate(run.model, run.val_set, run.mean, run.std, config.batch_size, stage)
            log(
                f"stage {stage} epoch {e + 1}/{epochs}: {'MSE' if stage == 1 else 'NLL'} {loss:.4f}"
                f"{', ' + report if report else ''} ({time.perf_counter() - started:.0f} s)"
            )
            save(run, last, done=(stage, e + 1))
        run.stage, run.epoch = stage + 1, 0


def _silent(line: str) -> None:
    pass
