"""The per-track head: friction, sigma and the 90% interval of each wheel track, read off the
backbone's feature map before its global pooling.

Each track pools the feature map's columns under its strip (rows averaged, columns weighted
by how much of each the strip covers: calibration.wheel_tracks.column_weights), and one
shared head reads each track's 512 pooled features: a sigma head built like the whole-ROI
one (513 -> 128 -> 512 -> 1 on [features, f]) and a point head, either Linear 512 -> 1 +
sigmoid like the whole-ROI head's and started from its weights, or with a hidden layer
(`hidden`: the features standardised, dropped out, 512 -> hidden -> 1 with a ReLU between,
sigmoid), which reads a damp track beside a dry one that a linear head on the same features
misses (benchmarks/README.md, friction per wheel track). The backbone is frozen, so its
per-column features are computed once per frame (the cache) and the head trains on those
arrays in seconds to minutes; the whole-ROI outputs are untouched.

A track pools a fifth of the feature map the whole ROI pools, and a point head trained freely
weighs the features three to four times as heavily as the whole-ROI head, so the int8
backbone's rounding moves the tracks' friction about three times as far as the whole ROI's (p99
0.016-0.019 against 0.006), over the int8 gate's limit. Two ways to lower that are here,
measured and not used for the bundled head (benchmarks/README.md, int8 of the tracks model):
holding the head near the whole-ROI head's weights (`anchor`), and showing both heads each
frame's columns from an int8 backbone with `consistency` times the mean |difference| of their
outputs (`quantised`). Both cost split recall, and neither takes the drift under the whole-ROI
head's own on a track's columns (p99 about 0.009).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.training import truncnorm
from siwnet.training.model import FEATURES, PIHead, SIWNet


class Standardise(nn.Module):
    """(x - mean) / std per feature, with the mean and std of the point head's training features
    (set by train_point): the hidden layer's input on a common scale, whatever the backbone's."""

    def __init__(self, features: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(features))
        self.register_buffer("std", torch.ones(features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class TrackHeads(nn.Module):
    """Feature map [N, 512, H, W] -> per track (friction, sigma, lower, upper), each [N]."""

    def __init__(
        self,
        column_weights: np.ndarray,
        dropout: float = 0.5,
        sigma_scale: float = 1.0,
        interval_level: float = DEFAULT_INTERVAL_LEVEL,
        hidden: int = 0,
        point_dropout: float = 0.2,
    ):
        super().__init__()
        # [tracks, W]: each row sums to 1, the share of each feature-map column in that track.
        self.register_buffer("column_weights", torch.as_tensor(np.asarray(column_weights), dtype=torch.float32))
        self.point: nn.Sequential = (
            nn.Sequential(nn.Linear(FEATURES, 1), nn.Sigmoid())
            if hidden == 0
            else nn.Sequential(
                Standardise(FEATURES),
                nn.Dropout(point_dropout),
                nn.Linear(FEATURES, hidden),
                nn.ReLU(),
                nn.Linear(hidden, 1),
                nn.Sigmoid(),
            )
        )
        self.pi_head = PIHead(dropout)
        self.sigma_scale = float(sigma_scale)
        self.interval_level = float(interval_level)

    @property
    def hidden(self) -> int:
        """The point head's hidden width, 0 for the linear head."""
        return 0 if len(self.point) == 2 else self.point[2].out_features

    @classmethod
    def from_model(cls, model: SIWNet, column_weights: np.ndarray, **options) -> TrackHeads:
        """Heads starting from the whole-ROI heads' weights (a track is a narrower ROI): the sigma
        head always, the point head where it is linear like the whole-ROI one."""
        heads = cls(column_weights, **options)
        if heads.hidden == 0:
            heads.point.load_state_dict(model.regressor.state_dict())
        heads.pi_head.load_state_dict(model.pi_head.state_dict())
        return heads

    def pooled(self, columns: torch.Tensor) -> torch.Tensor:
        """Per-column features [N, 512, W] -> per-track features [N, tracks, 512]."""
        return torch.einsum("ncw,tw->ntc", columns, self.column_weights)

    def heads(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pooled features [M, 512] -> (friction, sigma before the scale), each [M]."""
        friction = self.point(features).squeeze(1)
        return friction, self.pi_head(features, friction)

    def forward(self, feature_map: torch.Tensor):
        tracks = self.column_weights.shape[0]
        pooled = self.pooled(feature_map.mean(dim=2))
        friction, sigma = self.heads(pooled.reshape(-1, FEATURES))
        sigma = sigma * self.sigma_scale
        lower, upper = truncnorm.hdi(friction, sigma, self.interval_level)
        outputs = []
        for k in range(tracks):
            outputs += [value.reshape(-1, tracks)[:, k] for value in (friction, sigma, lower, upper)]
        return tuple(outputs)


def train_point(
    heads: TrackHeads,
    columns: np.ndarray,
    target: np.ndarray,
    epochs: int = 50,
    lr: float = 1e-3,
    weight_decay: float = 1e-4,
    seed: int = 0,
    log=None,
    quantised: np.ndarray | None = None,
    consistency: float = 0.0,
    balance: bool = False,
    gap: float = 0.0,
    anchor: float = 0.0,
    frames_per_step: int = 32,
) -> None:
    """Fit the point head on cached columns [N, 512, W] and targets [N, tracks] (L1 loss, Adam,
    `frames_per_step` frames a step; a head with a hidden layer first takes its standardisation
    from these frames). Options, each measured in benchmarks/README.md (friction per wheel track):
    - `balance`: each track sample weighted by the inverse frequency of its friction's tenth of
      [0, 1], so that the rarer low-friction tracks (a wet track beside a dry one at dusk) count as
      much as the many dry ones;
    - `gap`: plus `gap` times the mean |error of the difference between neighbouring tracks|: split
      detection reads that difference, and a per-track L1 fit lets both tracks' errors lean alike;
    - `anchor`: plus `anchor` times the mean squared difference between the head's weights and
      those it started from (the whole-ROI head's, whose outputs the int8 rounding moves less), so
      the head departs from them only where the tracks need it;
    - `quantised` (the same frames' columns from an int8 backbone): plus `consistency` times the
      mean |friction difference| between the two.

    For the linear head, few epochs at a low rate: it starts from the whole-ROI head, and longer
    training (150 epochs at 3e-3) fitted the training frames' tracks at the cost of false split
    alarms on held-out frames (8% against 2%, seed 102). A head with a hidden layer starts from
    random weights and takes longer (`make demo-tracks`: 200 epochs, 128 frames a step)."""
    if anchor > 0.0 and heads.hidden:
        raise ValueError(
            "anchor holds a linear point head near the whole-ROI head's weights; this head has a hidden layer"
        )
    tracks = heads.column_weights.shape[0]
    pooled = _pooled(heads, columns).reshape(-1, tracks, FEATURES)
    pooled_int8 = _pooled_pair(heads, pooled.reshape(-1, FEATURES), quantised, consistency)
    if pooled_int8 is not None:
        pooled_int8 = pooled_int8.reshape(-1, tracks, FEATURES)
    target_t = torch.as_tensor(np.asarray(target), dtype=torch.float32).reshape(-1, tracks)
    sample_weight = (
        friction_balance(target_t.numpy().ravel()).reshape(-1, tracks) if balance else torch.ones_like(target_t)
    )
    if heads.hidden:
        standardise, features = heads.point[0], pooled.reshape(-1, FEATURES)
        spread = features.std(dim=0)
        standardise.mean.copy_(features.mean(dim=0))
        # A feature that does not vary over the training frames (a channel the backbone never lights)
        # is left unscaled: divided by its tiny spread, a value it never had would swamp the head.
        standardise.std.copy_(torch.where(spread > 1e-3, spread, torch.ones_like(spread)))
    torch.manual_seed(seed)
    if heads.hidden:  # its weights drawn from the seed, so that a build is repeatable
        for layer in (heads.point[2], heads.point[4]):
            layer.reset_parameters()
    optimizer = torch.optim.Adam(heads.point.parameters(), lr=lr, weight_decay=weight_decay)
    start = heads.point[0].weight.detach().clone() if anchor > 0.0 else None
    rng = np.random.default_rng(seed)

    def friction_of(features: torch.Tensor) -> torch.Tensor:
        return heads.point(features.reshape(-1, FEATURES)).reshape(-1, tracks)

    for epoch in range(epochs):
        heads.train()
        for chosen in np.array_split(rng.permutation(len(target_t)), max(1, len(target_t) // frames_per_step)):
            friction, truth = friction_of(pooled[chosen]), target_t[chosen]
            loss = (sample_weight[chosen] * torch.abs(friction - truth)).mean()
            if gap > 0.0 and tracks > 1:
                error = (friction[:, :-1] - friction[:, 1:]) - (truth[:, :-1] - truth[:, 1:])
                loss = loss + gap * torch.abs(error).mean()
            if start is not None:
                loss = loss + anchor * torch.mean((heads.point[0].weight - start) ** 2)
            if pooled_int8 is not None:
                loss = loss + consistency * torch.abs(friction - friction_of(pooled_int8[chosen])).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        if log is not None and (epoch + 1) % 25 == 0:
            log(f"track point head epoch {epoch + 1}/{epochs}: L1 {loss.item():.4f}")
    heads.eval()


def train_sigma(
    heads: TrackHeads,
    columns: np.ndarray,
    target: np.ndarray,
    epochs: int = 60,
    lr: float = 1e-3,
    weight_decay: float = 1e-4,
    seed: int = 0,
    log=None,
    quantised: np.ndarray | None = None,
    consistency: float = 0.0,
) -> None:
    """Fit the sigma head with the truncated-normal likelihood on frames the point head did not see;
    with `quantised`, plus `consistency` times the mean |sigma difference| (without dropout) between
    the float and int8 columns' sigma, each beside its own friction."""
    pooled = _pooled(heads, columns)
    pooled_int8 = _pooled_pair(heads, pooled, quantised, consistency)
    target_t = torch.as_tensor(np.asarray(target).reshape(-1), dtype=torch.float32)
    with torch.no_grad():
        heads.eval()
        friction = heads.point(pooled).squeeze(1)
        friction_int8 = None if pooled_int8 is None else heads.point(pooled_int8).squeeze(1)
    torch.manual_seed(seed)
    optimizer = torch.optim.Adam(heads.pi_head.parameters(), lr=lr, weight_decay=weight_decay)
    rng = np.random.default_rng(seed)
    for epoch in range(epochs):
        heads.pi_head.train()
        for chosen in np.array_split(rng.permutation(len(target_t)), max(1, len(target_t) // 32)):
            sigma = heads.pi_head(pooled[chosen], friction[chosen])
            loss = truncnorm.nll_loss(target_t[chosen], friction[chosen], sigma)
            if pooled_int8 is not None and friction_int8 is not None:
                heads.pi_head.eval()  # the pair without dropout, as the deployed head runs
                pair = (
                    heads.pi_head(pooled[chosen], friction[chosen]),
                    heads.pi_head(pooled_int8[chosen], friction_int8[chosen]),
                )
                heads.pi_head.train()
                loss = loss + consistency * torch.abs(pair[0] - pair[1]).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        if log is not None and (epoch + 1) % 20 == 0:
            log(f"track sigma head epoch {epoch + 1}/{epochs}: NLL {loss.item():.4f}")
    heads.eval()


@torch.no_grad()
def predict(heads: TrackHeads, columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(friction, sigma before the scale), each [N, tracks], of cached columns."""
    heads.eval()
    pooled = _pooled(heads, columns)
    friction, sigma = heads.heads(pooled)
    tracks = heads.column_weights.shape[0]
    return (
        friction.numpy().reshape(-1, tracks).astype(np.float64),
        sigma.numpy().reshape(-1, tracks).astype(np.float64),
    )


def friction_balance(friction: np.ndarray, bins: int = 10) -> torch.Tensor:
    """Per-sample weights, mean 1: the inverse of how many samples share the sample's friction bin."""
    index = np.clip((np.asarray(friction) * bins).astype(int), 0, bins - 1)
    weights = 1.0 / np.bincount(index, minlength=bins)[index]
    return torch.as_tensor(weights / weights.mean(), dtype=torch.float32)


def _pooled_pair(
    heads: TrackHeads, pooled: torch.Tensor, quantised: np.ndarray | None, consistency: float
) -> torch.Tensor | None:
    """The int8 columns pooled as the float ones, or None when the consistency term is off."""
    if quantised is None or consistency <= 0.0:
        return None
    if np.shape(quantised)[0] != pooled.shape[0] // heads.column_weights.shape[0]:
        raise ValueError(f"{np.shape(quantised)[0]} frames of int8 columns for {pooled.shape[0]} track samples")
    return _pooled(heads, quantised)


def _pooled(heads: TrackHeads, columns: np.ndarray) -> torch.Tensor:
    with torch.no_grad():
        return heads.pooled(torch.as_tensor(np.asarray(columns), dtype=torch.float32)).reshape(-1, FEATURES)
