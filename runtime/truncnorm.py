"""The truncated normal on [0, 1] that SIWNet predicts: CDF, quantile, HDI, likelihood, scores.

The formulas are written once, against a small array namespace (`ops`), so that the
same code serves numpy here on the deployment side and torch on the training side
(the loss and the interval layer inside the exported ONNX graph). `NUMPY` is the numpy
namespace; `siwnet.training.truncnorm` builds the torch one. It sits in the runtime, which
fuses intervals along a drive (fusion.py); the evaluation of labelled data uses it from here.

Everything is elementwise and broadcasts; mu and sigma are the distribution's location
and scale before truncation, sigma is floored at SIGMA_FLOOR as in the paper.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL

SIGMA_FLOOR = 1e-4
LOWER, UPPER = 0.0, 1.0  # the support of the friction factor
_SQRT2 = math.sqrt(2.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

# A numpy array or float here, a torch tensor on the training side: the formulas only use
# arithmetic and the operators of `ops`.
Array = Any


def _np_clip(x: Array, lo: Array, hi: Array) -> Array:
    return np.clip(x, lo, hi)


# numpy has no erf; math.erf is exact to float64 and fast enough for evaluation sets.
NUMPY = SimpleNamespace(
    erf=np.vectorize(math.erf, otypes=[np.float64]),
    exp=np.exp,
    log=np.log,
    sqrt=np.sqrt,
    where=np.where,
    clip=_np_clip,
    floor_at=np.maximum,
    abs=np.abs,
)


def normal_pdf(x: Array, ops: SimpleNamespace = NUMPY) -> Array:
    return ops.exp(-0.5 * x * x - _LOG_SQRT_2PI)


def normal_cdf(x: Array, ops: SimpleNamespace = NUMPY) -> Array:
    return 0.5 * (1.0 + ops.erf(x / _SQRT2))


def normal_quantile(p: Array, ops: SimpleNamespace = NUMPY) -> Array:
    """Phi^-1(p) in closed form from elementary operators (ONNX has Erf but no Erfinv).

    M. Giles' single-precision erfinv polynomials ("Approximating the erfinv function",
    GPU Computing Gems, 2011), with w = -log((1 - x)(1 + x)) written as -log(4 p (1 - p))
    so that small p loses no precision to the cancellation in 1 + (2p - 1). One Newton step
    on Phi then removes most of the polynomial's error. p = 0 or 1 gives -inf / +inf.
    """
    x = 2.0 * p - 1.0
    w = -ops.log(4.0 * p * (1.0 - p))
    # central branch, w < 5
    wc = w - 2.5
    pc = 2.81022636e-08
    for c in (
        3.43273939e-07,
        -3.5233877e-06,
        -4.39150654e-06,
        0.00021858087,
        -0.00125372503,
        -0.00417768164,
        0.246640727,
        1.50140941,
    ):
        pc = c + pc * wc
    # tail branch, w >= 5
    wt = ops.sqrt(ops.floor_at(w, 5.0)) - 3.0
    pt = -0.000200214257
    for c in (
        0.000100950558,
        0.00134934322,
        -0.00367342844,
        0.00573950773,
        -0.0076224613,
        0.00943887047,
        1.00167406,
        2.83297682,
    ):
        pt = c + pt * wt
    z = _SQRT2 * ops.where(w < 5.0, pc, pt) * x
    # Newton on Phi(z) = p; the density floor keeps the far tails finite.
    step = (normal_cdf(z, ops) - p) / ops.floor_at(normal_pdf(z, ops), 1e-30)
    return z - ops.where(ops.abs(step) < 0.1, step, 0.0 * step)


def _standardise(mu: Array, sigma: Array, ops: SimpleNamespace) -> tuple[Array, Array, Array, Array, Array]:
    sigma = ops.floor_at(sigma, SIGMA_FLOOR)
    alpha = (LOWER - mu) / sigma
    beta = (UPPER - mu) / sigma
    cdf_alpha = normal_cdf(alpha, ops)
    mass = normal_cdf(beta, ops) - cdf_alpha  # Z, the mass of N(mu, sigma) on [0, 1]
    return sigma, alpha, beta, cdf_alpha, mass


def cdf(x: Array, mu: Array, sigma: Array, ops: SimpleNamespace = NUMPY) -> Array:
    """F(x) of TN(mu, sigma) on [0, 1]."""
    sigma, _, _, cdf_alpha, mass = _standardise(mu, sigma, ops)
    return ops.clip((normal_cdf((x - mu) / sigma, ops) - cdf_alpha) / mass, 0.0, 1.0)


def quantile(q: Array, mu: Array, sigma: Array, ops: SimpleNamespace = NUMPY) -> Array:
    """F^-1(q) of TN(mu, sigma) on [0, 1]."""
    sigma, _, _, cdf_alpha, mass = _standardise(mu, sigma, ops)
    x = mu + sigma * normal_quantile(cdf_alpha + q * mass, ops)
    return ops.clip(x, LOWER, UPPER)


def hdi(
    mu: Array, sigma: Array, level: float = DEFAULT_INTERVAL_LEVEL, ops: SimpleNamespace = NUMPY
) -> tuple[Array, Array]:
    """Highest-density interval holding `level` of TN(mu, sigma) on [0, 1].

    The density is symmetric about mu inside [0, 1], so the HDI is the central interval
    around F(mu) unless it would leave the support, in which case it starts at that end.
    """
    m = cdf(mu, mu, sigma, ops)
    half = 0.5 * level
    at_lower = m < half
    at_upper = m > 1.0 - half
    q_low = ops.where(at_upper, 1.0 - level + 0.0 * m, m - half)
    q_high = ops.where(at_lower, level + 0.0 * m, m + half)
    lower = ops.where(at_lower, 0.0 * m, quantile(q_low, mu, sigma, ops))
    upper = ops.where(at_upper, 1.0 + 0.0 * m, quantile(q_high, mu, sigma, ops))
    return lower, upper


def log_likelihood(y: Array, mu: Array, sigma: Array, ops: SimpleNamespace = NUMPY) -> Array:
    """log p(y) of TN(mu, sigma) on [0, 1], the paper's Eq. 4 (sigma floored at 1e-4)."""
    sigma, _, _, _, mass = _standardise(mu, sigma, ops)
    z = (y - mu) / sigma
    return -0.5 * z * z - _LOG_SQRT_2PI - ops.log(sigma) - ops.log(mass)


def _integral_cdf(x: Array, ops: SimpleNamespace) -> Array:
    """Antiderivative of Phi."""
    return x * normal_cdf(x, ops) + normal_pdf(x, ops)


def _integral_cdf_squared(x: Array, ops: SimpleNamespace) -> Array:
    """Antiderivative of Phi^2: x Phi^2 + 2 phi Phi - Phi(sqrt(2) x) / sqrt(pi)."""
    c = normal_cdf(x, ops)
    return x * c * c + 2.0 * normal_pdf(x, ops) * c - normal_cdf(_SQRT2 * x, ops) / math.sqrt(math.pi)


def crps(y: Array, mu: Array, sigma: Array, ops: SimpleNamespace = NUMPY) -> Array:
    """Continuous ranked probability score of TN(mu, sigma) on [0, 1] at y in [0, 1].

    CRPS = int_0^y F^2 dx + int_y^1 (1 - F)^2 dx, integrated in closed form in
    standardised units (x -> (x - mu) / sigma) and scaled back by sigma.
    """
    sigma, alpha, beta, cdf_alpha, mass = _standardise(mu, sigma, ops)
    cdf_beta = cdf_alpha + mass
    z = ops.clip((y - mu) / sigma, alpha, beta)

    def below(x: Array) -> Array:  # antiderivative of (Phi(x) - Phi(alpha))^2
        return _integral_cdf_squared(x, ops) - 2.0 * cdf_alpha * _integral_cdf(x, ops) + cdf_alpha * cdf_alpha * x

    def above(x: Array) -> Array:  # antiderivative of (Phi(beta) - Phi(x))^2
        return cdf_beta * cdf_beta * x - 2.0 * cdf_beta * _integral_cdf(x, ops) + _integral_cdf_squared(x, ops)

    standard = (below(z) - below(alpha) + above(beta) - above(z)) / (mass * mass)
    return sigma * standard


def interval_score(y: Array, lower: Array, upper: Array, level: float = DEFAULT_INTERVAL_LEVEL) -> Array:
    """Interval score of a central (1 - a) interval (Gneiting & Raftery 2007), a = 1 - level.

    Width plus 2/a times the distance by which y falls outside; lower is better.
    """
    a = 1.0 - level
    y, lower, upper = (np.asarray(v, dtype=np.float64) for v in (y, lower, upper))
    below = np.maximum(lower - y, 0.0)
    above = np.maximum(y - upper, 0.0)
    return (upper - lower) + (2.0 / a) * (below + above)
