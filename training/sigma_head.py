"""Stage 2 on a frozen backbone from the sigma head's inputs, computed once per frame.

The backbone and the point head do not change in stage 2, so each frame's head input
(the 512 features and f_hat) is computed once and the head trains on those arrays, in
seconds instead of a backbone pass per frame and epoch. Two switches of the training
config's `stage2` section choose what the head learns from:

- `data`: a labels CSV of frames the backbone never saw (a validation split, or a set of
  fresh synthetic seeds). On its training frames the backbone's errors are small and
  uniform, so a head trained there has little to learn about errors on new frames;
  empty: the training frames, as the paper does.
- `friction_input`: false drops f_hat from the head's input (the paper's ablation); the
  head keeps its 513 inputs with f_hat's weights at zero, so the model and its export
  are unchanged.

No augmentation is applied to the cached inputs; dropout on the features is.
"""

from __future__ import annotations

import numpy as np
import torch

from siwnet.training import truncnorm
from siwnet.training.model import FEATURES, PIHead, SIWNet
from siwnet.training.train_config import Stage2


@torch.no_grad()
def head_inputs(model: SIWNet, bevs, mean, std, batch_size: int = 16):
    """(features [N, 512], f_hat [N]) of uint8 BGR BEVs through the frozen backbone."""
    from siwnet.training.data import bev_to_tensor  # torch image code only where BEVs are given

    model.eval()
    features, friction = [], []
    for start in range(0, len(bevs), batch_size):
        x = torch.stack([bev_to_tensor(bev, mean, std) for bev in bevs[start : start + batch_size]])
        f = model.features(x)
        features.append(f)
        friction.append(model.regressor(f).squeeze(1))
    return torch.cat(features).numpy(), torch.cat(friction).numpy()


def train_head(features, friction, target, stage2: Stage2, seed: int = 0, batch_size: int = 32, log=None) -> PIHead:
    """A new sigma head trained on cached inputs with the truncated-normal likelihood (Adam)."""
    features = torch.as_tensor(np.asarray(features), dtype=torch.float32)
    friction = torch.as_tensor(np.asarray(friction), dtype=torch.float32)
    target = torch.as_tensor(np.asarray(target), dtype=torch.float32)
    if not stage2.friction_input:
        friction = torch.zeros_like(friction)
    torch.manual_seed(seed)
    head = PIHead(stage2.dropout)
    optimizer = torch.optim.Adam(head.parameters(), lr=stage2.lr, weight_decay=stage2.weight_decay)
    rng = np.random.default_rng(seed)
    for epoch in range(stage2.epochs):
        head.train()
        total = 0.0
        for chosen in np.array_split(rng.permutation(len(target)), max(1, len(target) // batch_size)):
            loss = truncnorm.nll_loss(target[chosen], friction[chosen], head(features[chosen], friction[chosen]))
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(chosen)
        if log is not None:
            log(f"stage 2 epoch {epoch + 1}/{stage2.epochs}: NLL {total / len(target):.4f}")
    if not stage2.friction_input:
        with torch.no_grad():
            head.net[0].weight[:, FEATURES] = 0.0  # f_hat's column: the head ignores f_hat exactly
    return head.eval()


@torch.no_grad()
def head_sigma(head: PIHead, features, friction) -> np.ndarray:
    head.eval()
    return (
        head(
            torch.as_tensor(np.asarray(features), dtype=torch.float32),
            torch.as_tensor(np.asarray(friction), dtype=torch.float32),
        )
        .numpy()
        .astype(np.float64)
    )


def with_head(model: SIWNet, head: PIHead) -> SIWNet:
    """The model with its sigma head replaced (in place)."""
    model.pi_head.load_state_dict(head.state_dict())
    return model
