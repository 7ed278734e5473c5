"""The truncated-normal maths of siwnet.runtime.truncnorm against scipy: the HDI property, likelihood
and scores; and its torch twins (siwnet.training.truncnorm) and the exported interval layer against it."""

import numpy as np
import pytest
from scipy import integrate, stats

from siwnet.runtime import truncnorm as tn

MU = np.linspace(0.0, 1.0, 101)
SIGMA = np.logspace(-4, 0, 60)


def scipy_dist(mu, sigma):
    sigma = np.maximum(sigma, tn.SIGMA_FLOOR)
    return stats.truncnorm((0 - mu) / sigma, (1 - mu) / sigma, loc=mu, scale=sigma)


def scipy_hdi(mu, sigma, level):
    dist = scipy_dist(mu, sigma)
    m = dist.cdf(mu)
    half = level / 2
    lower = np.where(m < half, 0.0, dist.ppf(np.clip(np.where(m > 1 - half, 1 - level, m - half), 0, 1)))
    upper = np.where(m > 1 - half, 1.0, dist.ppf(np.clip(np.where(m < half, level, m + half), 0, 1)))
    return lower, upper


def grid():
    mu, sigma = np.meshgrid(MU, SIGMA, indexing="ij")
    return mu.ravel(), sigma.ravel()


@pytest.fixture(scope="module")
def onnx_interval(tmp_path_factory):
    """The interval layer alone, exported the way the model's graph is, run by onnxruntime."""
    torch = pytest.importorskip("torch")
    import onnxruntime as ort

    from siwnet.export.onnx_export import _quiet_exporter
    from siwnet.training import truncnorm as torch_tn

    class Interval(torch.nn.Module):
        def __init__(self, level):
            super().__init__()
            self.level = level

        def forward(self, mu, sigma):
            return torch_tn.hdi(mu, sigma, self.level)

    sessions = {}
    for level in (0.9, 0.8):
        path = tmp_path_factory.mktemp("interval") / f"interval_{level}.onnx"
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
        sessions[level] = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])

    def run(mu, sigma, level):
        return sessions[level].run(None, {"mu": mu.astype(np.float32), "sigma": sigma.astype(np.float32)})

    return run


@pytest.mark.parametrize("level", [0.9, 0.8])
@pytest.mark.slow
def test_onnx_interval_matches_scipy_in_float32(onnx_interval, level):
    mu, sigma = grid()
    assert {0.0, 1.0} <= set(mu) and np.isclose(sigma.min(), 1e-4) and np.isclose(sigma.max(), 1.0)
    lower, upper = onnx_interval(mu, sigma, level)
    # The reference sees exactly the float32 inputs that onnxruntime saw.
    ref_lower, ref_upper = scipy_hdi(
        mu.astype(np.float32).astype(np.float64), sigma.astype(np.float32).astype(np.float64), level
    )
    assert np.max(np.abs(lower - ref_lower)) <= 2e-5
    assert np.max(np.abs(upper - ref_upper)) <= 2e-5


def test_numpy_interval_matches_scipy():
    mu, sigma = grid()
    lower, upper = tn.hdi(mu, sigma, 0.9)
    ref_lower, ref_upper = scipy_hdi(mu, sigma, 0.9)
    assert np.max(np.abs(lower - ref_lower)) <= 1e-6 and np.max(np.abs(upper - ref_upper)) <= 1e-6


def test_torch_flavour_equals_numpy_flavour():
    torch = pytest.importorskip("torch")
    from siwnet.training import truncnorm as torch_tn

    mu, sigma = grid()
    lower, upper = torch_tn.hdi(torch.from_numpy(mu), torch.from_numpy(sigma), 0.9)
    ref_lower, ref_upper = tn.hdi(mu, sigma, 0.9)
    np.testing.assert_allclose(lower.numpy(), ref_lower, atol=1e-12)
    np.testing.assert_allclose(upper.numpy(), ref_upper, atol=1e-12)
    y = np.clip(mu + 0.1, 0, 1)
    ll = torch_tn.log_likelihood(torch.from_numpy(y), torch.from_numpy(mu), torch.from_numpy(sigma))
    np.testing.assert_allclose(ll.numpy(), tn.log_likelihood(y, mu, sigma), rtol=1e-12)


@pytest.mark.slow
def test_hdi_holds_the_mass_and_no_shorter_interval_does():
    rng = np.random.default_rng(0)
    mu = np.concatenate([[0.0, 1.0, 0.5, 0.02, 0.98], rng.uniform(0, 1, 60)])
    sigma = np.concatenate([[0.05, 0.3, 1.0, 1e-4, 0.5], np.exp(rng.uniform(np.log(1e-3), 0, 60))])
    for level in (0.9, 0.8):
        lower, upper = tn.hdi(mu, sigma, level)
        for m, s, lo, hi in zip(mu, sigma, lower, upper):
            dist = scipy_dist(m, s)
            assert dist.cdf(hi) - dist.cdf(lo) == pytest.approx(level, abs=1e-5)
            # Brute force: every interval [a, F^-1(F(a) + level)] on a fine grid of a.
            start = np.linspace(0.0, dist.ppf(1 - level), 20001)
            end = dist.ppf(np.minimum(dist.cdf(start) + level, 1.0))
            assert hi - lo <= np.min(end - start) + 1e-6


def test_cdf_quantile_and_likelihood_against_scipy():
    mu, sigma = grid()
    dist = scipy_dist(mu, sigma)
    for q in (0.05, 0.5, 0.95):
        np.testing.assert_allclose(tn.quantile(q, mu, sigma), dist.ppf(q), atol=1e-6)
    x = np.clip(mu + 0.05, 0, 1)
    np.testing.assert_allclose(tn.cdf(x, mu, sigma), dist.cdf(x), atol=1e-9)
    y = np.clip(mu + 0.5 * sigma, 0, 1)
    np.testing.assert_allclose(tn.log_likelihood(y, mu, sigma), dist.logpdf(y), rtol=1e-9, atol=1e-9)


def test_sigma_is_floored():
    assert tn.log_likelihood(0.5, 0.5, 0.0) == pytest.approx(tn.log_likelihood(0.5, 0.5, 1e-4))
    lower, upper = tn.hdi(np.array([0.5]), np.array([0.0]))
    assert upper[0] - lower[0] == pytest.approx(2 * 1.6448536 * 1e-4, rel=1e-4)


@pytest.mark.parametrize(
    "y,mu,sigma",
    [(0.3, 0.5, 0.1), (0.0, 0.2, 0.3), (1.0, 0.9, 0.05), (0.55, 0.5, 1e-3), (0.7, 0.0, 1.0), (0.5, 1.0, 0.5)],
)
def test_crps_against_numerical_integration(y, mu, sigma):
    dist = scipy_dist(mu, sigma)
    points = [mu, y]
    below, _ = integrate.quad(
        lambda x: dist.cdf(x) ** 2, 0, y, points=[p for p in points if 0 < p < y] or None, limit=200
    )
    above, _ = integrate.quad(
        lambda x: (1 - dist.cdf(x)) ** 2, y, 1, points=[p for p in points if y < p < 1] or None, limit=200
    )
    assert tn.crps(y, mu, sigma) == pytest.approx(below + above, rel=1e-6, abs=1e-10)


def test_crps_of_a_sharp_correct_forecast_is_near_zero_and_grows_with_error():
    assert tn.crps(0.5, 0.5, 1e-4) < 1e-4
    assert tn.crps(0.6, 0.5, 1e-4) == pytest.approx(0.1, abs=1e-4)  # a point mass: CRPS = |error|


def test_interval_score_hand_computed():
    # inside: the width; outside: width + 2/a * miss, a = 0.1
    assert tn.interval_score(0.5, 0.4, 0.6, 0.9) == pytest.approx(0.2)
    assert tn.interval_score(0.3, 0.4, 0.6, 0.9) == pytest.approx(0.2 + 20 * 0.1)
    assert tn.interval_score(0.65, 0.4, 0.6, 0.8) == pytest.approx(0.2 + 10 * 0.05)
