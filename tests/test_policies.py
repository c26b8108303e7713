"""MCP's composition (Eq. 11, sigma the variance) and the policies' shapes and gradients."""
import numpy as np
import pytest
import torch

from imitation.learning.policies import ActionDistribution, build, compose

torch.manual_seed(0)


def test_composition_is_the_normalised_product_of_the_weighted_densities():
    k, A = 4, 3
    w = torch.tensor([[0.9, 0.2, 0.5, 0.05]], dtype=torch.float64)
    mu = torch.randn(1, k, A, dtype=torch.float64)
    var = torch.rand(1, k, A, dtype=torch.float64) * 0.5 + 0.05
    mean, variance = compose(w, mu, var)
    x = np.linspace(-12, 12, 200_001)
    for a in range(A):
        # prod_i N(x; mu_i, var_i)^{w_i}, normalised numerically on a grid
        log_p = sum(w[0, i].item() * (-0.5 * (x - mu[0, i, a].item()) ** 2 / var[0, i, a].item()) for i in range(k))
        p = np.exp(log_p - log_p.max())
        p /= np.trapezoid(p, x)
        m = np.trapezoid(x * p, x)
        v = np.trapezoid((x - m) ** 2 * p, x)
        assert mean[0, a].item() == pytest.approx(m, abs=1e-6)
        assert variance[0, a].item() == pytest.approx(v, rel=1e-5)


def test_composition_is_not_the_typos_or_the_std_mixups():
    w = torch.tensor([[1.0, 0.5]])
    mu = torch.tensor([[[0.0], [1.0]]])
    var = torch.tensor([[[1.0], [0.25]]])
    mean, variance = compose(w, mu, var)
    # precisions w/var: 1 and 2 -> variance 1/3, mean (0 + 2 * 1) / 3
    assert variance.item() == pytest.approx(1 / 3) and mean.item() == pytest.approx(2 / 3)
    typo_mean = (w[0] / var[0, :, 0] * mu[0, :, 0]).sum() / w.sum()  # Eq. 6's 1 / sum w normaliser
    assert mean.item() != pytest.approx(typo_mean.item())
    std = var.sqrt()
    std_as_variance = 1 / (w[0] / std[0, :, 0]).sum()
    assert variance.item() != pytest.approx(std_as_variance.item())


def test_one_primitive_and_identical_primitives():
    mu, var = torch.randn(6, 1, 5), torch.rand(6, 1, 5) + 0.1
    mean, variance = compose(torch.ones(6, 1), mu, var)
    torch.testing.assert_close(mean, mu[:, 0])
    torch.testing.assert_close(variance, var[:, 0])
    w = torch.rand(6, 1) * 0.9 + 0.1
    mean, variance = compose(w, mu, var)           # k = 1: the primitive's mean, its variance / w
    torch.testing.assert_close(mean, mu[:, 0])
    torch.testing.assert_close(variance, var[:, 0] / w)
    same_mu, same_var = mu.expand(6, 4, 5), var.expand(6, 4, 5)
    mean, _ = compose(torch.rand(6, 4) * 0.9 + 0.1, same_mu, same_var)
    torch.testing.assert_close(mean, mu[:, 0])


def test_mcp_shapes_gating_range_and_gradients_to_both_networks():
    policy = build("mcp", 196, 392, 28, k=8)
    s, g = torch.randn(16, 196), torch.randn(16, 392)
    w = policy.gate(s, g)
    assert w.shape == (16, 8)
    # w(s, g): both the state and the goal move the weights, which are not normalised (Eq. 11).
    assert not torch.allclose(policy.gate(s, torch.randn(16, 392)), w)
    assert not torch.allclose(policy.gate(torch.randn(16, 196), g), w)
    assert not torch.allclose(w.sum(dim=1), torch.ones(16))
    mu, var = policy.primitives(s)
    assert mu.shape == var.shape == (16, 8, 28) and (var > 0).all()
    d = policy(s, g)
    assert d.mean.shape == d.std.shape == (16, 28) and policy.value(s, g).shape == (16,)
    loss = d.log_prob(torch.randn(16, 28)).mean() + policy.value(s, g).mean()
    loss.backward()
    for name in ("primitive_encoder", "primitive_heads", "gate_state", "gate_goal", "value_net"):
        grads = [p.grad for n, p in policy.named_parameters() if n.startswith(name)]
        assert grads and all(gr is not None and gr.abs().sum() > 0 for gr in grads), name


def test_primitives_see_only_the_state():
    policy = build("mcp", 10, 6, 3, k=4)
    s = torch.randn(2, 10)
    a, _ = policy.primitives(s)
    torch.testing.assert_close(policy.primitives(s)[0], a)
    d1, d2 = policy(s, torch.zeros(2, 6)), policy(s, torch.ones(2, 6))
    assert not torch.allclose(d1.mean, d2.mean)  # the goal acts through the gate alone


def test_scratch_and_registry():
    policy = build("scratch", 10, 6, 3, std=0.1)
    d = policy(torch.randn(4, 10), torch.randn(4, 6))
    assert torch.all(d.std == 0.1) and d.mean.shape == (4, 3)
    with pytest.raises(ValueError, match="unknown policy"):
        build("transformer", 10, 6, 3)


def test_log_prob_matches_torch():
    d = ActionDistribution(torch.randn(5, 3), torch.rand(5, 3) + 0.1)
    a = torch.randn(5, 3)
    ref = torch.distributions.Normal(d.mean, d.std).log_prob(a).sum(-1)
    torch.testing.assert_close(d.log_prob(a), ref)
    torch.testing.assert_close(d.entropy(), torch.distributions.Normal(d.mean, d.std).entropy().sum(-1))
