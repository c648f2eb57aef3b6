"""Fusion of the modality features: selective (soft-mask) fusion or plain concatenation."""

from __future__ import annotations

import torch
from torch import nn


class SelectiveFusion(nn.Module):
    """Soft selective fusion (Chen et al. 2019, DeepTIO eq. 3-4).

    ``m_X = sigmoid(W_X [a_T; a_H; a_I])`` for each modality X and ``a_fused = [a_X * m_X]``. The
    masks ``W_X`` (no bias, as the public code) are stacked row-wise into one square matrix, so one
    matrix product yields all masks: ``sum(dims)^2`` weights (paper: 9216^2 ~ 85 M).
    """

    def __init__(self, dims: list[int]):
        super().__init__()
        self.dims = list(dims)
        n = sum(dims)
        self.masks = nn.Linear(n, n, bias=False)
        self.out_dim = n

    def forward(self, features: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Features (N, d_X) in modality order -> (fused (N, sum d), masks (N, sum d))."""
        a = torch.cat(features, dim=-1)
        m = torch.sigmoid(self.masks(a))
        return a * m, m


class ConcatFusion(nn.Module):
    """Plain concatenation (the ablation without selective fusion); masks are all ones."""

    def __init__(self, dims: list[int]):
        super().__init__()
        self.dims = list(dims)
        self.out_dim = sum(dims)

    def forward(self, features: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        a = torch.cat(features, dim=-1)
        return a, torch.ones_like(a)
