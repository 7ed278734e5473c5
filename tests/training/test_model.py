import pytest

torch = pytest.importorskip("torch")

from siwnet.training.model import SIWNet  # noqa: E402


def count(parameters):
    return sum(p.numel() for p in parameters)


def test_parameter_counts_match_the_design():
    model = SIWNet()
    assert count(model.point_parameters()) == 4_906_305
    assert count(model.pi_parameters()) == 132_353
    assert count(model.parameters()) == 5_038_658


def test_forward_returns_friction_sigma_and_features_in_range():
    torch.manual_seed(0)
    model = SIWNet().eval()
    with torch.no_grad():
        friction, sigma, features = model(torch.randn(3, 3, 324, 324))
    assert friction.shape == (3,) and sigma.shape == (3,) and features.shape == (3, 512)
    assert torch.all((friction > 0) & (friction < 1)) and torch.all((sigma > 0) & (sigma < 1))
    # The PI head sees f_hat: changing it changes sigma.
    assert not torch.allclose(model.pi_head(features, friction), model.pi_head(features, 1 - friction))


def test_dropout_only_in_training_mode():
    torch.manual_seed(0)
    model = SIWNet()
    features, friction = torch.randn(4, 512), torch.rand(4)
    model.pi_head.eval()
    assert torch.equal(model.pi_head(features, friction), model.pi_head(features, friction))
    model.pi_head.train()
    assert not torch.equal(model.pi_head(features, friction), model.pi_head(features, friction))
