"""Accuracy of the ONNX interval layer: onnxruntime float32 vs scipy.stats.truncnorm float64.

    python benchmarks/interval_accuracy.py

Exports the interval layer the way the model's graph holds it, runs it on 101 values of
mu in [0, 1] x 60 log-spaced sigma in [1e-4, 1] and prints the largest absolute error of
each bound, at levels 0.9 and 0.8. Needs the [train] and [dev] extras (torch, scipy).
"""

import tempfile
from pathlib import Path

import numpy as np
import torch
from scipy import stats

from siwnet.export.onnx_export import _quiet_exporter
from siwnet.model_contract import DEFAULT_INTERVAL_LEVEL
from siwnet.runtime.session import open_session
from siwnet.training import truncnorm


class Interval(torch.nn.Module):
    def __init__(self, level):
        super().__init__()
        self.level = level

    def forward(self, mu, sigma):
        return truncnorm.hdi(mu, sigma, self.level)


def reference(mu, sigma, level):
    dist = stats.truncnorm(-mu / sigma, (1 - mu) / sigma, loc=mu, scale=sigma)
    m, half = dist.cdf(mu), level / 2
    lower = np.where(m < half, 0.0, dist.ppf(np.clip(np.where(m > 1 - half, 1 - level, m - half), 0, 1)))
    upper = np.where(m > 1 - half, 1.0, dist.ppf(np.clip(np.where(m < half, level, m + half), 0, 1)))
    return lower, upper


def main():
    mu, sigma = (a.ravel() for a in np.meshgrid(np.linspace(0, 1, 101), np.logspace(-4, 0, 60), indexing="ij"))
    mu32, sigma32 = mu.astype(np.float32), sigma.astype(np.float32)
    with tempfile.TemporaryDirectory() as folder:
        for level in (DEFAULT_INTERVAL_LEVEL, 0.8):
            path = Path(folder) / "interval.onnx"
            n = torch.export.Dim("n")
            with _quiet_exporter():
                torch.onnx.export(
                    Interval(level).eval(),
                    (torch.rand(4), torch.rand(4)),
                    str(path),
                    input_names=["mu", "sigma"],
                    output_names=["lower", "upper"],
                    dynamic_shapes=({0: n}, {0: n}),
                    opset_version=18,
                    dynamo=True,
                )
            session = open_session(path)
            lower, upper = session.run(None, {"mu": mu32, "sigma": sigma32})
            ref_lower, ref_upper = reference(mu32.astype(np.float64), sigma32.astype(np.float64), level)
            print(
                f"level {level}: max |lower error| {np.max(np.abs(lower - ref_lower)):.2e}, "
                f"max |upper error| {np.max(np.abs(upper - ref_upper)):.2e} over {mu.size} (mu, sigma) pairs "
                "(contract: 2e-5)"
            )


if __name__ == "__main__":
    main()
