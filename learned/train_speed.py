"""Training-step throughput of a preset, fp32 against bf16 autocast, measured in one process.

Both precisions run the same odometry step (forward, pose loss, backward, RMSprop step) on the same
random batch of ``batch_cuts`` cuts of ``cut_length`` pairs, alternating step by step so that a
changing machine load hits both alike; the figures are medians over ``steps`` timed steps each, after
one warm-up step. ``samples_per_s`` counts frame pairs (``batch_cuts * cut_length`` per step).
"""

from __future__ import annotations

import time

import numpy as np
import torch

from hybrid_tio.learned.fast_path import cpu_has_bf16
from hybrid_tio.learned.losses import PoseLossConfig, pose_loss
from hybrid_tio.learned.model import build
from hybrid_tio.learned.presets import ModelConfig


def train_step_rates(
    cfg: ModelConfig, batch_cuts: int = 4, cut_length: int = 8, steps: int = 10, seed: int = 0
) -> dict:
    """``{preset, batch_pairs, threads, bf16_native, fp32_steps_per_s, bf16_steps_per_s, fp32_samples_per_s,
    bf16_samples_per_s, bf16_speedup}`` for the network ``cfg``."""
    g = torch.Generator().manual_seed(seed)
    th = torch.randn(batch_cuts, cut_length, 2, cfg.height, cfg.width, generator=g)
    imu = torch.randn(batch_cuts, cut_length, cfg.imu_samples, 7, generator=g)
    y = 0.1 * torch.randn(batch_cuts, cut_length, 6, generator=g)
    nets = {}
    for name in ("fp32", "bf16"):
        torch.manual_seed(seed)
        model = build(cfg).train()
        nets[name] = (model, torch.optim.RMSprop(model.parameters(), lr=1e-4))

    def step(name: str) -> float:
        model, opt = nets[name]
        t = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=name == "bf16"):
            out = model(th, imu)
        loss = pose_loss(out["t"], out["r"], y, PoseLossConfig())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return time.perf_counter() - t

    times: dict[str, list[float]] = {"fp32": [], "bf16": []}
    for name in times:
        step(name)
    for _ in range(steps):
        for name in times:
            times[name].append(step(name))
    rate = {k: 1.0 / float(np.median(v)) for k, v in times.items()}
    pairs = batch_cuts * cut_length
    return {
        "preset": cfg.preset,
        "batch_pairs": pairs,
        "threads": torch.get_num_threads(),
        "bf16_native": cpu_has_bf16(),
        "fp32_steps_per_s": round(rate["fp32"], 3),
        "bf16_steps_per_s": round(rate["bf16"], 3),
        "fp32_samples_per_s": round(rate["fp32"] * pairs, 2),
        "bf16_samples_per_s": round(rate["bf16"] * pairs, 2),
        "bf16_speedup": round(rate["bf16"] / rate["fp32"], 3),
    }
