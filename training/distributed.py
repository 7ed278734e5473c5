"""Where training runs: the device, mixed precision, and data parallelism under torchrun.

One process trains on one device. Started by `torchrun --nproc-per-node N siwnet train ...`
(which sets RANK, WORLD_SIZE, LOCAL_RANK and the rendezvous address), every process joins
a process group (gloo on CPU, nccl on CUDA) and trains the same model on its own share
of each batch with DistributedDataParallel, which averages the gradients, so one step of
N processes on B/N frames each is one step on the global batch B:

- Data: every epoch's order is a DistributedSampler's permutation, seeded from (seed,
  stage) with `set_epoch(epoch)`, so each process takes its share of the same shuffled
  list; the per-process batch is batch_size / N (it must divide). Augmentation of a frame
  is seeded from (seed, stage, epoch, frame), so it does not depend on which process draws it.
- BatchNorm is plain BatchNorm, as in one process: in training mode each process
  normalises its B/N frames with their own statistics (not SyncBatchNorm), and the running
  statistics kept for inference are rank 0's, broadcast to the others at every forward.
- The epoch's loss and the validation predictions are gathered from every process.
  Checkpoints and log lines are written by rank 0 only; all processes read the same
  checkpoint on --resume.

The process keeps this as module state (`placement()`), as torch.distributed keeps its
process group: the training code asks where it runs instead of threading it through
every function. Without torchrun, it is one process on the chosen device, and nothing
of this module changes the single-process arithmetic.

This module is the only place that chooses a device: the rest of the training code uses
`.to(placement().device)`, never `.cuda()`.
"""

from __future__ import annotations

import datetime
import os
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from siwnet.training.train_config import TrainingError

DEVICE_CHOICES = ("auto", "cpu", "cuda")


def select_device(requested: str, cuda_available: bool, local_rank: int = 0) -> torch.device:
    """auto: the process's CUDA device when there is one, else the CPU; cuda without one is an error."""
    if requested not in DEVICE_CHOICES:
        raise TrainingError(f"device must be one of {', '.join(DEVICE_CHOICES)}, not {requested!r}")
    if requested == "cpu" or (requested == "auto" and not cuda_available):
        return torch.device("cpu")
    if not cuda_available:
        raise TrainingError("device cuda: no CUDA device is available to this process (choose cpu or auto)")
    return torch.device("cuda", local_rank)


def backend_for(device: torch.device) -> str:
    return "nccl" if device.type == "cuda" else "gloo"


def per_process_batch(batch_size: int, world_size: int) -> int:
    """The global batch split over the processes; TrainingError when it does not divide."""
    if batch_size % world_size:
        raise TrainingError(
            f"batch_size {batch_size} does not divide over {world_size} processes: "
            f"use a multiple of {world_size} (the global batch stays batch_size)"
        )
    return batch_size // world_size


@dataclass
class Placement:
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    rank: int = 0
    world_size: int = 1
    amp: bool = False
    loader_workers: int = 0
    scaler: torch.amp.GradScaler | None = None

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


_placement = Placement()


def placement() -> Placement:
    return _placement


def setup(
    device: str = "auto",
    amp: bool = False,
    loader_workers: int = 0,
    environ=os.environ,
    cuda_available: bool | None = None,
) -> Placement:
    """Choose the device and, under torchrun, join the process group; returns the placement."""
    global _placement
    if loader_workers < 0:
        raise TrainingError(f"loader workers must be 0 or more, not {loader_workers}")
    world_size = int(environ.get("WORLD_SIZE", "1"))
    rank, local_rank = int(environ.get("RANK", "0")), int(environ.get("LOCAL_RANK", "0"))
    chosen = select_device(device, torch.cuda.is_available() if cuda_available is None else cuda_available, local_rank)
    if amp and chosen.type != "cuda":
        raise TrainingError(
            "mixed precision (amp) is for CUDA (float16 on the GPU); on the CPU train in float32 without it"
        )
    if chosen.type == "cuda":
        torch.cuda.set_device(chosen)
    if world_size > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group(
            backend_for(chosen),
            timeout=datetime.timedelta(minutes=30),
            device_id=chosen if chosen.type == "cuda" else None,
        )
    scaler = torch.amp.GradScaler("cuda") if amp else None
    _placement = Placement(chosen, rank, world_size, amp, loader_workers, scaler)
    return _placement


def teardown(finished: bool = True) -> None:
    """Leave the process group and go back to one process on the CPU. A finished run waits
    for every process first; a failed one does not (the others may be gone)."""
    global _placement
    if torch.distributed.is_initialized():
        if finished:
            torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    _placement = Placement()


# Data ----------------------------------------------------------------------------------


class _Sized:
    def __init__(self, length: int):
        self.length = length

    def __len__(self) -> int:
        return self.length


def epoch_order(count: int, rng: np.random.Generator, stage_seed: int, epoch: int) -> np.ndarray:
    """This process's frames of the epoch, in order.

    One process: the permutation of `rng` (the single-process recipe). Under torchrun: the
    DistributedSampler's share, seeded with the stage's seed and set_epoch(epoch).
    """
    where = placement()
    if not where.distributed:
        return rng.permutation(count)
    sampler = torch.utils.data.DistributedSampler(
        _Sized(count), num_replicas=where.world_size, rank=where.rank, shuffle=True, seed=stage_seed
    )
    sampler.set_epoch(epoch)
    return np.fromiter(iter(sampler), dtype=np.int64)


def batch_size(global_batch: int) -> int:
    return per_process_batch(global_batch, placement().world_size)


def process_seed(seed: int) -> int:
    """The seed of this process's own draws (dropout): the seed itself in one process."""
    where = placement()
    if not where.distributed:
        return seed
    return int(np.random.SeedSequence((seed, where.rank)).generate_state(1)[0])


def shard(count: int) -> np.ndarray:
    """This process's part of an evaluation set (every index once over all processes)."""
    where = placement()
    return np.arange(where.rank, count, where.world_size)


def gather(values: torch.Tensor, count: int) -> np.ndarray:
    """The per-frame values of every process's shard, back in frame order (float32 numpy)."""
    values = values.detach().float()
    where = placement()
    if not where.distributed:
        return values.cpu().numpy()
    size = -(-count // where.world_size)
    padded = torch.zeros(size, dtype=torch.float32, device=values.device)
    padded[: len(values)] = values
    parts = [torch.zeros_like(padded) for _ in range(where.world_size)]
    torch.distributed.all_gather(parts, padded)
    result = np.zeros(count, np.float32)
    for rank, part in enumerate(parts):
        indices = np.arange(rank, count, where.world_size)
        result[indices] = part.cpu().numpy()[: len(indices)]
    return result


def average(value: float) -> float:
    """The mean of a per-process number (the epoch's loss: every process has as many frames)."""
    where = placement()
    if not where.distributed:
        return value
    tensor = torch.tensor([value], dtype=torch.float64, device=where.device)
    torch.distributed.all_reduce(tensor)
    return float(tensor.item()) / where.world_size


# Model -----------------------------------------------------------------------------------


class _Autocast(nn.Module):
    """Runs a module's forward under CUDA float16 autocast when --amp is on; float32 outputs."""

    def __init__(self, inner: nn.Module, enabled: bool):
        super().__init__()
        self.inner, self.enabled = inner, enabled

    def forward(self, *args):
        with torch.autocast("cuda", dtype=torch.float16, enabled=self.enabled):
            out = self.inner(*args)
        if not self.enabled:
            return out
        return tuple(o.float() for o in out) if isinstance(out, tuple) else out.float()


class _AutocastCall:
    """A plain function (the backbone's `features`) under the same autocast as _Autocast."""

    def __init__(self, function, enabled: bool):
        self.function, self.enabled = function, enabled

    def __call__(self, *args):
        with torch.autocast("cuda", dtype=torch.float16, enabled=self.enabled):
            out = self.function(*args)
        return out.float() if self.enabled else out


class _Stage2Net:
    """The SIWNet that stage 2 sees: the frozen backbone and point head as they are, the
    trained PI head data-parallel. Anything else is the model's own attribute."""

    def __init__(self, model: nn.Module, head: nn.Module, amp: bool):
        self._model = model
        self.features = _AutocastCall(model.features, amp)
        self.regressor = _Autocast(model.regressor, amp)
        self.pi_head = _Autocast(head, amp)

    def __getattr__(self, name):
        return getattr(self._model, name)


def for_stage(model: nn.Module, stage: int):
    """What a stage's epochs call: the model itself in one process on float32; under torchrun the
    trained part wrapped in DistributedDataParallel (stage 1: the whole forward, whose PI head
    takes no part in the loss; stage 2: the PI head)."""
    where = placement()
    if not where.distributed and not where.amp:
        return model
    device_ids = [where.device.index] if where.device.type == "cuda" else None
    if stage == 1:
        net = (
            nn.parallel.DistributedDataParallel(model, device_ids=device_ids, find_unused_parameters=True)
            if where.distributed
            else model
        )
        return _Autocast(net, where.amp)  # .train() reaches the model: it is a submodule
    head = (
        nn.parallel.DistributedDataParallel(model.pi_head, device_ids=device_ids)
        if where.distributed
        else model.pi_head
    )
    return _Stage2Net(model, head, where.amp)


def backward_and_step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    """loss.backward() and optimizer.step(), through the gradient scaler under --amp."""
    scaler = placement().scaler
    if scaler is None:
        loss.backward()
        optimizer.step()
        return
    scaler.scale(loss).backward()
    scaler.step(optimizer)
    scaler.update()
