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

from siwnet.training.camera_augment import augment_crop
from siwnet.training.data import AugmentSettings, BevDataset, augment_bev, bev_to_tensor


class _Frames(torch.utils.data.Dataset):
    """Frame index -> (normalised NCHW tensor, friction target), augmented when settings are given.

    With `views` 2: two views of the frame, each augmented with its own draws ([2, C, H, W]).
    The camera augmentations (on the frame's ROI crop, before the warp) draw from a generator
    of their own, so that the paper's augmentations draw the same numbers with them or without.
    """

    def __init__(
        self,
        dataset: BevDataset,
        mean: Sequence[float],
        std: Sequence[float],
        seed: int | None,
        augment: AugmentSettings | None,
        degrade: bool = False,
        views: int = 1,
    ):
        self.dataset, self.mean, self.std, self.seed, self.augment = dataset, mean, std, seed, augment
        self.degrade, self.views = degrade, views

    def __len__(self) -> int:
        return len(self.dataset)

    def _view(self, index: int, view: int) -> np.ndarray:
        camera = getattr(self.augment, "camera", None) if self.augment is not None else None
        if camera is not None and camera.enabled and self.dataset.roi is not None:
            rng = np.random.default_rng((self.seed, int(index), 2 * view + 1))
            crop = augment_crop(self.dataset.crop(index), self.dataset.roi, rng, camera, self.degrade)
            bev = self.dataset.roi.warp(crop)
        else:
            bev = self.dataset.bev(index)
        if self.augment is not None:
            key = (self.seed, int(index)) if view == 0 else (self.seed, int(index), 2 * view)
            bev = augment_bev(bev, np.random.default_rng(key), self.augment)
        return bev_to_tensor(bev, self.mean, self.std)

    def __getitem__(self, index: int):
        target = torch.tensor(self.dataset.friction(index), dtype=torch.float32)
        if self.views == 1:
            return self._view(index, 0), target
        return torch.stack([self._view(index, view) for view in range(self.views)]), target


def frame_batches(
    dataset: BevDataset,
    indices: Iterable[int],
    batch_size: int,
    mean,
    std,
    seed: int | None = None,
    augment: AugmentSettings | None = None,
    workers: int = 0,
    device: torch.device = torch.device("cpu"),
    degrade: bool = False,
    views: int = 1,
) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """(x, y) batches of the frames in `indices`, in that order, on `device` (x: [B, views, C, H, W] with views 2)."""
    order = [int(i) for i in indices]
    if not order:
        return
    if workers and dataset.cache:
        dataset.preload()  # forked workers share the filled cache instead of each decoding every frame
    loader = torch.utils.data.DataLoader(
        _Frames(dataset, mean, std, seed, augment, degrade, views),
        batch_size=batch_size,
        sampler=order,
        num_workers=workers,
        pin_memory=device.type == "cuda",
    )
    for x, y in loader:
        yield x.to(device, non_blocking=True), y.to(device, non_blocking=True)
