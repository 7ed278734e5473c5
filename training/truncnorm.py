"""Torch flavour of the truncated-normal math in siwnet.labelled.truncnorm.

The formulas live in one place (siwnet.labelled.truncnorm); this module only supplies
torch operators, all of which export to ONNX (Erf, Exp, Log, Sqrt, Where, Clip, Max).
"""

from types import SimpleNamespace

import torch

from siwnet.labelled import truncnorm as _math

TORCH = SimpleNamespace(
    erf=torch.erf,
    exp=torch.exp,
    log=torch.log,
    sqrt=torch.sqrt,
    where=torch.where,
    clip=torch.clamp,
    floor_at=lambda x, floor: torch.clamp(x, min=floor),
    abs=torch.abs,
)

SIGMA_FLOOR = _math.SIGMA_FLOOR


def cdf(x, mu, sigma):
    return _math.cdf(x, mu, sigma, TORCH)


def quantile(q, mu, sigma):
    return _math.quantile(q, mu, sigma, TORCH)


def hdi(mu, sigma, level=0.9):
    return _math.hdi(mu, sigma, level, TORCH)


def log_likelihood(y, mu, sigma):
    return _math.log_likelihood(y, mu, sigma, TORCH)


def nll_loss(y, mu, sigma):
    """Stage-2 loss: mean negative log-likelihood of the targets (paper Eq. 4)."""
    return -log_likelihood(y, mu, sigma).mean()


def crps(y, mu, sigma):
    return _math.crps(y, mu, sigma, TORCH)
