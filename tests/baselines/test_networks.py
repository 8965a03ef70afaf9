import math

import pytest
import torch

from baselines.networks import (ContextEncoder, Ensemble, PooledContextEncoder, TanhGaussianPolicy, kl_to_unit_gaussian,
                               product_of_gaussians)


def test_ensemble_members_are_independent_mlps():
    g = torch.Generator().manual_seed(0)
    net = Ensemble(2, 5, (7, 7), 1, g)
    x = torch.randn(4, 5)
    out = net(x)
    assert out.shape == (2, 4, 1)
    for k in range(2):  # member k is the plain MLP of its own weights
        h = x
        for i, (w, b) in enumerate(zip(net.weights, net.biases)):
            h = h @ w[k] + b[k]
            if i < 2:
                h = torch.relu(h)
        torch.testing.assert_close(out[k], h)
    assert not torch.equal(out[0], out[1])


def test_rlkit_initialisation():
    net = Ensemble(1, 10, (300,), 3, torch.Generator().manual_seed(0))
    w0, b0 = net.weights[0][0], net.biases[0][0, 0]
    assert w0.abs().max() <= 1 / math.sqrt(300) + 1e-7  # rlkit's fanin_init reads size(0) = outputs
    assert torch.all(b0 == 0.1)
    assert net.weights[1].abs().max() <= 3e-3 and net.biases[1].abs().max() <= 3e-3


def test_frozen_params_give_input_gradients_only():
    net = Ensemble(2, 3, (4,), 1, torch.Generator().manual_seed(0))
    x = torch.randn(5, 3, requires_grad=True)
    net(x, params=net.frozen_params()).sum().backward()
    assert x.grad is not None and all(p.grad is None for p in net.parameters())


def test_policy_log_prob_matches_torch_distributions():
    g = torch.Generator().manual_seed(0)
    policy = TanhGaussianPolicy(4, (16, 16), 2, g)
    x = torch.randn(6, 4)
    action, mean, log_std, log_prob, pre_tanh = policy(x, generator=torch.Generator().manual_seed(1))
    normal = torch.distributions.Normal(mean, log_std.exp())
    expected = (normal.log_prob(pre_tanh) - torch.log(1 - action.pow(2) + 1e-6)).sum(1, keepdim=True)
    torch.testing.assert_close(log_prob, expected)
    assert action.abs().max() < 1
    det, *_ = policy(x, deterministic=True)
    torch.testing.assert_close(det, torch.tanh(mean))


def test_product_of_gaussians_and_kl():
    mu = torch.tensor([[[1.0], [3.0]]])
    var = torch.tensor([[[1.0], [1.0]]])
    post_mu, post_var = product_of_gaussians(mu, var)
    torch.testing.assert_close(post_mu, torch.tensor([[2.0]]))
    torch.testing.assert_close(post_var, torch.tensor([[0.5]]))
    assert kl_to_unit_gaussian(torch.zeros(3, 5), torch.ones(3, 5)).item() == pytest.approx(0.0)
    kl = torch.distributions.kl_divergence(torch.distributions.Normal(post_mu, post_var.sqrt()),
                                           torch.distributions.Normal(0.0, 1.0)).sum()
    torch.testing.assert_close(kl_to_unit_gaussian(post_mu, post_var), kl)


def test_more_context_sharpens_the_posterior():
    enc = ContextEncoder(3, (8,), 2, torch.Generator().manual_seed(0))
    c = torch.randn(1, 40, 3)
    var_few = product_of_gaussians(*enc(c[:, :4]))[1]
    var_many = product_of_gaussians(*enc(c))[1]
    assert torch.all(var_many < var_few)


def test_pooled_encoder_is_one_gaussian_of_the_whole_context_in_any_order():
    enc = PooledContextEncoder(3, (8, 8), 2, torch.Generator().manual_seed(0))
    c = torch.randn(4, 10, 3)
    mu, var = enc.posterior(c, True)
    assert mu.shape == var.shape == (4, 2) and torch.all(var > 0)
    shuffled = c[:, torch.randperm(10)]
    torch.testing.assert_close(enc.posterior(shuffled, True), (mu, var))  # a set, not a sequence
    assert not torch.allclose(mu[0], mu[1]), "different contexts give different posteriors"
    mu_no_ib, var_no_ib = enc.posterior(c, False)
    torch.testing.assert_close(mu_no_ib, mu)
    assert torch.all(var_no_ib == 0)


def test_pooled_encoder_combines_transitions():
    """It can read a context as a whole: trained on XOR of two transitions' signs (which no sum of
    per-transition evidence in a fixed direction can give), it fits it; the product of Gaussians does not."""
    gen = torch.Generator().manual_seed(0)
    signs = torch.randint(0, 2, (256, 2), generator=gen).float() * 2 - 1
    context = signs[:, :, None]  # two one-number transitions per task
    target = (signs[:, 0] * signs[:, 1])[:, None]  # +1 if the signs agree

    def fitted_error(enc):  # the posterior mean itself fitted to the target
        opt = torch.optim.Adam(enc.parameters(), lr=1e-3)
        for _ in range(500):
            loss = (enc.posterior(context, True)[0] - target).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        return float(loss.detach())

    assert fitted_error(PooledContextEncoder(1, (32, 32), 1, torch.Generator().manual_seed(1))) < 0.1
    assert fitted_error(ContextEncoder(1, (32, 32), 1, torch.Generator().manual_seed(1))) > 0.5


def test_the_weighted_mean_without_bottleneck_is_the_products_mean_with_no_variance():
    enc = ContextEncoder(3, (8,), 2, torch.Generator().manual_seed(0))
    c = torch.randn(4, 10, 3)
    factor_mu, factor_var = enc(c)
    mu, var = enc.posterior(c, False, weighted=True)
    torch.testing.assert_close(mu, product_of_gaussians(factor_mu, factor_var)[0])
    assert torch.all(var == 0)  # deterministic, as oyster's z without the bottleneck
    w = 1.0 / factor_var  # by hand: each factor's mean weighted by its precision
    torch.testing.assert_close(mu, (w * factor_mu).sum(1) / w.sum(1))
    assert not torch.allclose(mu, enc.posterior(c, False)[0]), "not the plain mean of the factors' means"
    torch.testing.assert_close(enc.posterior(c[:, torch.randperm(10)], False, weighted=True)[0], mu)


def test_the_pooled_encoder_has_no_factors_to_weight():
    enc = PooledContextEncoder(3, (8, 8), 2, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="pooled encoder .* no precisions to weight by"):
        enc.posterior(torch.randn(2, 5, 3), False, weighted=True)
