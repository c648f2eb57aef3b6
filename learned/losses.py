"""Training losses: pose regression (Huber), hallucination (Huber or L2), Gaussian NLL and beta-NLL.

Units. Labels are ``[t (m), euler (rad)]``. The paper's loss ``H(t) + alpha H(r)`` with Huber
delta = 1 and alpha = 0.001 was tuned on **degree** labels (public code). On radian labels the same
loss is ``H_1(t) + alpha s^2 H_{1/s}(r)`` with ``s = 180/pi``, i.e. a rotation weight of
``0.001 * s^2 ~ 3.283`` and a rotation Huber threshold of 1 deg = 0.01745 rad: exactly the paper's
loss, evaluated on radians. ``PoseLossConfig`` defaults to that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F

DEG = 180.0 / math.pi
"""Degrees per radian."""


@dataclass
class PoseLossConfig:
    """Regression loss ``H_delta_t(t_hat - t) + w_r H_delta_r(r_hat - r)`` averaged over pairs."""

    trans_delta_m: float = 1.0
    """Huber threshold on translation errors, m (paper: delta = 1)."""
    rot_weight: float = 0.001 * DEG**2
    """Weight of the rotation term on radian labels: the paper's alpha = 0.001 on degrees times (180/pi)^2 ~ 3.283."""
    rot_delta_rad: float = 1.0 / DEG
    """Huber threshold on rotation errors, rad: the paper's delta = 1 deg."""


def huber(x: torch.Tensor, delta: float) -> torch.Tensor:
    """Element-wise Huber ``0.5 x^2`` for ``|x| <= delta`` else ``delta (|x| - delta/2)``."""
    return F.huber_loss(x, torch.zeros_like(x), reduction="none", delta=delta)


def pose_loss(t_hat: torch.Tensor, r_hat: torch.Tensor, y: torch.Tensor, cfg: PoseLossConfig) -> torch.Tensor:
    """Paper eq. (6): mean over pairs of summed Huber terms; ``y`` (..., 6) = [t, euler]."""
    lt = huber(t_hat - y[..., :3], cfg.trans_delta_m).sum(-1)
    lr = huber(r_hat - y[..., 3:], cfg.rot_delta_rad).sum(-1)
    return (lt + cfg.rot_weight * lr).mean()


def hallucination_loss(
    a_h: torch.Tensor, a_v: torch.Tensor, kind: Literal["huber", "l2"] = "huber", delta: float = 1.0
) -> torch.Tensor:
    """Paper eq. (5): discrepancy between hallucinated and (frozen) teacher visual features.

    ``huber``: Huber (delta = 1) on each feature's error, summed over features, averaged over pairs;
    ``l2``: ``0.5 ||xi||^2`` the same way (the paper's Table I comparison).
    """
    xi = a_h - a_v
    per = huber(xi, delta) if kind == "huber" else 0.5 * xi**2
    return per.sum(-1).mean()


def gaussian_nll(e: torch.Tensor, L: torch.Tensor, log_diag: torch.Tensor, beta: float = 0.0) -> torch.Tensor:
    """Mean Gaussian NLL of errors ``e`` (..., 6) under ``Sigma = L L^T`` (constant 3 log 2pi dropped).

    ``0.5 ||L^-1 e||^2 + sum_i log L_ii`` (= 0.5 e^T Sigma^-1 e + 0.5 log|Sigma|), via a triangular solve.
    ``beta > 0``: beta-NLL (Seitzer et al. 2022) generalised to a full covariance: each pair's NLL is
    weighted by stop-grad(|Sigma|^(beta/6)), the geometric-mean variance to the power beta.
    """
    z = torch.linalg.solve_triangular(L, e.unsqueeze(-1), upper=False).squeeze(-1)
    nll = 0.5 * (z**2).sum(-1) + log_diag.sum(-1)
    if beta > 0:
        nll = nll * torch.exp(2.0 * beta / 6.0 * log_diag.sum(-1)).detach()
    return nll.mean()
