"""SIWNet: a one-block-per-stage ResNet backbone, a point head and a prediction-interval head.

Module names follow the public reference implementation, so that its two state dicts
(`*_base.pth`: backbone + `regressor`; `*_pi.pth`: `net`) map onto this model key by key.
"""

from __future__ import annotations

import torch
from torch import nn

FEATURES = 512


class BasicBlock(nn.Module):
    """Two 3x3 conv + BN with an identity or 1x1-conv + BN shortcut."""

    def __init__(self, in_channels: int, channels: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, channels, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)
        self.downsample = None
        if stride != 1 or in_channels != channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, channels, 1, stride, bias=False), nn.BatchNorm2d(channels)
            )

    def forward(self, x):
        shortcut = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + shortcut)


class PIHead(nn.Module):
    """sigma_hat from [features, f_hat]: 513 -> 128 -> 512 -> 1, sigmoid.

    Dropout on the features is active only in training mode (stage 2 of the recipe).
    """

    def __init__(self, dropout: float = 0.5):
        super().__init__()
        self.feature_dropout = nn.Dropout(dropout)
        self.net = nn.Sequential(
            nn.Linear(FEATURES + 1, 128), nn.ReLU(), nn.Linear(128, 512), nn.ReLU(), nn.Linear(512, 1), nn.Sigmoid()
        )

    def forward(self, features, friction):
        x = torch.cat([self.feature_dropout(features), friction.unsqueeze(1)], dim=1)
        return self.net(x).squeeze(1)


class SIWNet(nn.Module):
    """Input: normalised RGB, N x 3 x H x W. Output: friction f_hat [N], sigma_hat [N], features [N, 512]."""

    def __init__(self, dropout: float = 0.5):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = nn.Sequential(BasicBlock(64, 64, 1))
        self.layer2 = nn.Sequential(BasicBlock(64, 128, 2))
        self.layer3 = nn.Sequential(BasicBlock(128, 256, 2))
        self.layer4 = nn.Sequential(BasicBlock(256, 512, 2))
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.regressor = nn.Sequential(nn.Linear(FEATURES, 1), nn.Sigmoid())
        self.pi_head = PIHead(dropout)
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")

    def features(self, x):
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)

    def forward(self, x):
        features = self.features(x)
        friction = self.regressor(features).squeeze(1)
        sigma = self.pi_head(features, friction)
        return friction, sigma, features

    def point_parameters(self):
        """Backbone + point head: what stage 1 trains."""
        return [p for name, p in self.named_parameters() if not name.startswith("pi_head.")]

    def pi_parameters(self):
        """The PI head: what stage 2 trains."""
        return list(self.pi_head.parameters())
