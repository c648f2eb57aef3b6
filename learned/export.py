"""ONNX export of DeepTIO for a fixed number of pairs per call, with the pose-LSTM state as explicit
inputs and outputs so that a runtime can carry it across calls like ``hybrid_tio.learned.inference``.

Graph inputs: ``thermal`` (1, S, 2, H, W), ``imu`` (1, S, samples, 7), ``h0``/``c0`` (layers, 1,
hidden). Outputs: ``t`` (1, S, 3) m, ``r`` (1, S, 3) Euler rad, ``L`` (1, S, 6, 6) Cholesky factor
of the label-space covariance (before the model's ``cov_scale``), ``h1``/``c1``.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import torch
from torch import nn

from hybrid_tio.core import atomic
from hybrid_tio.learned.model import DeepTIO

OPSET = 17
"""ONNX opset of the export."""


class _Exportable(nn.Module):
    def __init__(self, model: DeepTIO):
        super().__init__()
        self.model = model

    def forward(self, thermal, imu, h0, c0):
        out = self.model(thermal, imu, (h0, c0))
        h1, c1 = out["state"]
        return out["t"], out["r"], out["L"], h1, c1


def example_inputs(model: DeepTIO, pairs: int) -> tuple[torch.Tensor, ...]:
    """Zero-state example inputs for ``pairs`` pairs."""
    cfg = model.cfg
    g = torch.Generator().manual_seed(0)
    state = torch.zeros(cfg.regressor_layers, 1, cfg.regressor_hidden)
    return (torch.randn(1, pairs, 2, cfg.height, cfg.width, generator=g),
            torch.randn(1, pairs, cfg.imu_samples, 7, generator=g), state, state.clone())


def export_onnx(model: DeepTIO, path: str | Path, pairs: int = 8) -> Path:
    """Write the ONNX graph atomically; returns ``path``."""
    path = Path(path)
    wrapper = _Exportable(model.eval())
    with atomic.atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(wrapper, example_inputs(model, pairs), str(tmp), opset_version=OPSET, dynamo=False,
                          input_names=["thermal", "imu", "h0", "c0"], output_names=["t", "r", "L", "h1", "c1"])
    return path
