"""Stateful pose regressor: a multi-layer LSTM over the pair sequence and decoupled FC heads."""

from __future__ import annotations

import torch
from torch import nn

LstmState = tuple[torch.Tensor, torch.Tensor]
"""(h, c), each (layers, N, hidden)."""


def mlp_head(in_dim: int, hidden: list[int], out_dim: int, dropout: float) -> nn.Sequential:
    """FC layers ``in -> hidden... -> out`` with ReLU and dropout between FC layers (paper: 128-64-3, 0.25)."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU(inplace=True), nn.Dropout(dropout)]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class PoseRegressor(nn.Module):
    """LSTM over time (state carried between calls) + translation, rotation and covariance heads.

    The LSTM sees a real time axis: (N, S, in_dim) for S consecutive pairs, so its state links the
    pairs of a cut during training and the whole sequence at inference (never a time axis of 1 per
    call with the state thrown away, the public code's fault).
    """

    def __init__(
        self, in_dim: int, hidden: int, layers: int, head_dims: list[int], dropout: float, cov_outputs: int = 21
    ):
        super().__init__()
        self.lstm = nn.LSTM(in_dim, hidden, num_layers=layers, batch_first=True)
        self.trans = mlp_head(hidden, head_dims, 3, dropout)
        self.rot = mlp_head(hidden, head_dims, 3, dropout)
        self.cov = mlp_head(hidden, head_dims, cov_outputs, dropout)

    def forward(
        self, x: torch.Tensor, state: LstmState | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, LstmState]:
        """(N, S, in_dim) -> translation (N, S, 3) m, Euler (N, S, 3) rad, covariance params (N, S, 21), state."""
        h, state = self.lstm(x, state)
        return self.trans(h), self.rot(h), self.cov(h), state
