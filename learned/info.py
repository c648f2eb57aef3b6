"""Size and cost of a network preset/variant: what ``hybrid-tio model-info`` prints."""

from __future__ import annotations

import torch

from hybrid_tio.learned.flops import gflop_per_pair
from hybrid_tio.learned.model import build, count_params
from hybrid_tio.learned.presets import ModelConfig


def model_info(cfg: ModelConfig, teacher: bool = False) -> dict:
    """``{"params", "gflop_per_frame", "input_size": [W, H]}``; a "frame" is one network pair."""
    model = build(cfg, teacher=teacher).eval()
    x = torch.zeros(1, 1, 6 if teacher else 2, cfg.height, cfg.width)
    imu = torch.zeros(1, 1, cfg.imu_samples, 7)
    return {
        "params": count_params(model),
        "gflop_per_frame": round(gflop_per_pair(model, x, imu), 4),
        "input_size": [cfg.width, cfg.height],
    }
