"""Losses: known values, the paper's degree loss on radian labels, NLL values and gradients, beta-NLL."""
from __future__ import annotations

import math

import torch

from hybrid_tio.learned.covariance import cholesky_from_params
from hybrid_tio.learned.losses import DEG, PoseLossConfig, gaussian_nll, hallucination_loss, huber, pose_loss


def test_huber_known_values():
    x = torch.tensor([0.5, -2.0, 3.0])
    torch.testing.assert_close(huber(x, 1.0), torch.tensor([0.125, 1.5, 2.5]))


def test_pose_loss_equals_paper_loss_on_degrees():
    torch.manual_seed(0)
    y = torch.randn(4, 8, 6) * 0.1
    t_hat, r_hat = y[..., :3] + 0.3 * torch.randn(4, 8, 3), y[..., 3:] + 0.05 * torch.randn(4, 8, 3)
    paper = (huber(t_hat - y[..., :3], 1.0).sum(-1) + 0.001 * huber(DEG * (r_hat - y[..., 3:]), 1.0).sum(-1)).mean()
    torch.testing.assert_close(pose_loss(t_hat, r_hat, y, PoseLossConfig()), paper, rtol=1e-5, atol=1e-7)


def test_hallucination_losses():
    a, b = torch.tensor([[0.0, 3.0]]), torch.tensor([[0.5, 0.0]])
    torch.testing.assert_close(hallucination_loss(a, b, "huber"), torch.tensor(0.125 + 2.5))
    torch.testing.assert_close(hallucination_loss(a, b, "l2"), torch.tensor(0.125 + 4.5))


def test_nll_matches_multivariate_normal():
    torch.manual_seed(1)
    p = torch.randn(5, 21, dtype=torch.float64)
    L, ld = cholesky_from_params(p, -7.0, 2.0)
    e = torch.randn(5, 6, dtype=torch.float64)
    mvn = torch.distributions.MultivariateNormal(torch.zeros(6, dtype=torch.float64), scale_tril=L)
    ref = -(mvn.log_prob(e) + 3 * math.log(2 * math.pi)).mean()
    torch.testing.assert_close(gaussian_nll(e, L, ld), ref)


def test_nll_gradients():
    torch.manual_seed(2)
    p = torch.randn(3, 21, dtype=torch.float64, requires_grad=True)
    e = torch.randn(3, 6, dtype=torch.float64, requires_grad=True)

    def f(p, e):
        L, ld = cholesky_from_params(p, -1.0, 1.0)
        return gaussian_nll(e, L, ld)

    assert torch.autograd.gradcheck(f, (p, e))
    L, ld = cholesky_from_params(p, -1.0, 1.0)
    (g,) = torch.autograd.grad(gaussian_nll(e, L, ld), e)
    S = L @ L.transpose(-1, -2)
    torch.testing.assert_close(g, torch.linalg.solve(S, e.unsqueeze(-1)).squeeze(-1) / 3)  # d/de = Sigma^-1 e / N


def test_beta_nll_weights_by_stopped_determinant():
    p = torch.zeros(2, 21, dtype=torch.float64, requires_grad=True)
    e = torch.ones(2, 6, dtype=torch.float64)
    L, ld = cholesky_from_params(p, -7.0, 2.0)
    plain = gaussian_nll(e, L, ld)
    beta = gaussian_nll(e, L, ld, beta=0.5)
    sigma2 = math.exp(2 * -2.5)  # sigmoid(0) = 0.5 -> log L_ii = -2.5
    torch.testing.assert_close(beta, plain * sigma2**0.5)
    (g_plain,) = torch.autograd.grad(plain, p, retain_graph=True)
    (g_beta,) = torch.autograd.grad(beta, p)
    torch.testing.assert_close(g_beta, g_plain * sigma2**0.5)  # the weight carries no gradient
