"""Feature encoders: FlowNetSimple through conv6 on an image pair, grid average pooling, IMU LSTM."""

from __future__ import annotations

import math

import torch
from torch import nn

KERNELS: tuple[int, ...] = (7, 5, 5, 3, 3, 3, 3, 3, 3)
"""FlowNetS kernel sizes of conv1, conv2, conv3, conv3_1, conv4, conv4_1, conv5, conv5_1, conv6."""
STRIDES: tuple[int, ...] = (2, 2, 2, 1, 2, 1, 2, 1, 2)
"""FlowNetS strides of the same layers (total down-sampling 64)."""
IMU_CHANNELS = 7
"""IMU encoder input per sample: gyro (3, rad s^-1), accel (3, m s^-2), dt (s), all normalised."""


def conv_output_size(width: int, height: int) -> tuple[int, int]:
    """Spatial size (W, H) of the conv6 activation for an input of ``width`` x ``height`` px."""
    w, h = width, height
    for k, s in zip(KERNELS, STRIDES):
        p = (k - 1) // 2
        w = (w + 2 * p - k) // s + 1
        h = (h + 2 * p - k) // s + 1
    return w, h


class FlowNetSEncoder(nn.Module):
    """FlowNetSimple conv1..conv6 (LeakyReLU 0.1) on a pair stacked as 6 channels.

    Input (N, 6, H, W): frame k-1 then frame k, each 3 channels; output the conv6 activation
    (N, channels[-1], H/64, W/64).
    """

    def __init__(self, channels: list[int]):
        super().__init__()
        if len(channels) != len(KERNELS):
            raise ValueError(f"FlowNetS needs {len(KERNELS)} channel counts, got {len(channels)}")
        layers: list[nn.Module] = []
        c_in = 6
        for c, k, s in zip(channels, KERNELS, STRIDES):
            layers += [nn.Conv2d(c_in, c, k, s, (k - 1) // 2), nn.LeakyReLU(0.1, inplace=True)]
            c_in = c
        self.net = nn.Sequential(*layers)
        self.out_channels = c_in

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def _pool_matrix(n_in: int, n_out: int) -> torch.Tensor:
    """(n_in, n_out) averaging matrix with the bins of ``adaptive_avg_pool``."""
    P = torch.zeros(n_in, n_out)
    for i in range(n_out):
        a, b = (i * n_in) // n_out, math.ceil((i + 1) * n_in / n_out)
        P[a:b, i] = 1.0 / (b - a)
    return P


class GridPool(nn.Module):
    """Adaptive average pooling of a fixed-size map to ``rows x cols`` cells, flattened channel-major.

    Written as two small matrix products so that it exports to ONNX for any sizes and fails loudly
    when the map's size is not the one the model was built for.
    """

    def __init__(self, in_w: int, in_h: int, rows: int, cols: int):
        super().__init__()
        if rows > in_h or cols > in_w:
            raise ValueError(f"cannot pool a {in_w}x{in_h} conv6 map to {cols}x{rows} cells: input too small")
        self.register_buffer("ph", _pool_matrix(in_h, rows), persistent=False)
        self.register_buffer("pw", _pool_matrix(in_w, cols), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.einsum("nchw,hr,wk->ncrk", x, self.ph, self.pw)
        return y.flatten(1)


class ImuEncoder(nn.Module):
    """One LSTM over the IMU samples of a frame pair; all hidden states are flattened (paper: 20 x 256 = 5120)."""

    def __init__(self, samples: int, hidden: int):
        super().__init__()
        self.samples = samples
        self.lstm = nn.LSTM(IMU_CHANNELS, hidden, batch_first=True)
        self.out_dim = samples * hidden

    def forward(self, imu: torch.Tensor) -> torch.Tensor:
        """(N, samples, 7) -> (N, samples * hidden)."""
        out, _ = self.lstm(imu)
        return out.flatten(1)
