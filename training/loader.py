"""Batches for training and validation: a torch DataLoader over the BEVs, with `--loader-workers`.

Each frame's augmentation draws from its own generator, seeded from (epoch seed, frame
index), so a batch holds the same pixels whichever process or loader worker made it:
`--loader-workers` changes the speed, never the weights, and a frame is augmented alike
in one process and under torchrun.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import numpy as np
import torch

from siwnet.training.data import AugmentSettings, BevDataset, augment_bev, bev_to_tensor


class _Frames(torch.utils.data.Dataset):
    """Frame index -> (normalised NCHW tensor, friction target), augmented when settings are given."""

    def __init__(self, dataset: BevDataset, mean: Sequence[float], std: Sequence[float], seed: int | None,
                 augment: AugmentSettings | None):
        self.dataset, self.mean, self.std, self.seed, self.augment = dataset, mean, std, seed, augment

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int):
        bev = self.dataset.bev(index)
        if self.augment is not None:
            bev = augment_bev(bev, np.random.default_rng((self.seed, int(index))), self.augment)
        return bev_to_tensor(bev, self.mean, self.std), torch.tensor(self.dataset.friction(index), dtype=torch.float32)


def frame_batches(dataset: BevDataset, indices: Iterable[int], batch_size: int, mean, std, seed: int | None = None,
                  augment: AugmentSettings | None = None, workers: int = 0,
                  device: torch.device = torch.device("cpu")) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """(x, y) batches of the frames in `indices`, in that order, on `device`."""
    order = [int(i) for i in indices]
    if not order:
        return
    if workers and dataset.cache:
        dataset.preload()  # forked workers share the filled cache instead of each decoding every frame
    loader = torch.utils.data.DataLoader(_Frames(dataset, mean, std, seed, augment), batch_size=batch_size,
                                         sampler=order, num_workers=workers, pin_memory=device.type == "cuda")
    for x, y in loader:
        yield x.to(device, non_blocking=True), y.to(device, non_blocking=True)
