"""Torch operators for the truncated-normal maths of siwnet.runtime.truncnorm.

siwnet.runtime.truncnorm is the numpy reference: the formulas of the truncated normal on
[0, 1] (CDF, quantile, HDI, likelihood, CRPS), written once against an array namespace.
Training needs the same formulas on torch tensors twice: for the stage-2 loss, which must
be differentiable, and for the interval layer of the exported model, which must trace into
the ONNX graph. This module only supplies the torch namespace and thin twins that pass it;
every operator exports to ONNX (Erf, Exp, Log, Sqrt, Where, Clip, Max).
"""

from types import SimpleNamespace

import torch

from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.runtime import truncnorm as _math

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


def hdi(mu, sigma, level=DEFAULT_INTERVAL_LEVEL):
    return _math.hdi(mu, sigma, level, TORCH)


def log_likelihood(y, mu, sigma):
    return _math.log_likelihood(y, mu, sigma, TORCH)


def nll_loss(y, mu, sigma):
    """Stage-2 loss: mean negative log-likelihood of the targets (paper Eq. 4)."""
    return -log_likelihood(y, mu, sigma).mean()


def crps(y, mu, sigma):
    return _math.crps(y, mu, sigma, TORCH)
