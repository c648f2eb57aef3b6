"""Analytic operation count of one forward pass per frame pair (multiply-adds x 2)."""

from __future__ import annotations

import torch
from torch import nn


def gflop_per_pair(model: nn.Module, *inputs: torch.Tensor) -> float:
    """GFLOP of ``model(*inputs)`` divided by the number of pairs N*S in the inputs.

    Counts convolutions, linear layers and LSTMs (4 gates, input and recurrent products); the
    element-wise work (activations, pooling, masks) is below 1 % and left out.
    """
    total = [0.0]

    def conv(m: nn.Conv2d, _inp, out):
        k = m.kernel_size[0] * m.kernel_size[1]
        total[0] += 2.0 * out.numel() * (m.in_channels // m.groups) * k

    def linear(m: nn.Linear, inp, _out):
        total[0] += 2.0 * inp[0].numel() / m.in_features * m.in_features * m.out_features

    def lstm(m: nn.LSTM, inp, _out):
        steps = inp[0].numel() / m.input_size
        for layer in range(m.num_layers):
            d_in = m.input_size if layer == 0 else m.hidden_size
            total[0] += 2.0 * steps * 4 * m.hidden_size * (d_in + m.hidden_size)

    hooks = []
    for mod in model.modules():
        if isinstance(mod, nn.Conv2d):
            hooks.append(mod.register_forward_hook(conv))
        elif isinstance(mod, nn.Linear):
            hooks.append(mod.register_forward_hook(linear))
        elif isinstance(mod, nn.LSTM):
            hooks.append(mod.register_forward_hook(lstm))
    try:
        with torch.no_grad():
            model(*inputs)
    finally:
        for h in hooks:
            h.remove()
    pairs = inputs[0].shape[0] * inputs[0].shape[1]
    return total[0] / pairs / 1e9
