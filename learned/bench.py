"""Inference benchmark: eager fp32 vs the fast path, and the measured bf16 GEMM peak, in one process.

``fps`` counts frame pairs per second with the encoders batched over ``pairs`` consecutive pairs
(one network call), as ``hybrid_tio.learned.inference`` runs them; the LSTM state is carried.
``roofline_fraction = fast_fps * gflop_per_frame / gemm_bf16_gflops``.
"""
from __future__ import annotations

import time

import torch

from hybrid_tio.learned.fast_path import FastModel, cpu_has_bf16
from hybrid_tio.learned.flops import gflop_per_pair
from hybrid_tio.learned.model import build
from hybrid_tio.learned.presets import preset


def _rate(fn, work: float, min_s: float, min_reps: int = 2) -> float:
    """Work units per second of ``fn`` (best of repeated timings after one warm-up call)."""
    fn()
    best, total, reps = float("inf"), 0.0, 0
    while reps < min_reps or total < min_s:
        t = time.perf_counter()
        fn()
        dt = time.perf_counter() - t
        best, total, reps = min(best, dt), total + dt, reps + 1
    return work / best


def gemm_bf16_gflops(n: int = 2048, min_s: float = 1.0) -> float:
    """Measured bf16 matrix-multiply throughput (n x n x n), GFLOP/s; fp32 where bf16 is not native."""
    dtype = torch.bfloat16 if cpu_has_bf16() else torch.float32
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    return _rate(lambda: torch.mm(a, b), 2.0 * n**3 / 1e9, min_s)


def bench_inference(preset_name: str, size: tuple[int, int] | None = None, pairs: int = 8, min_s: float = 2.0, seed: int = 0) -> dict:
    """Benchmark JSON for a preset (random weights: speed and numerics do not depend on training)."""
    cfg = preset(preset_name, size=size)
    torch.manual_seed(seed)
    model = build(cfg).eval()
    g = torch.Generator().manual_seed(seed + 1)
    th = torch.randn(1, pairs, 2, cfg.height, cfg.width, generator=g)
    imu = torch.randn(1, pairs, cfg.imu_samples, 7, generator=g)
    gflop = gflop_per_pair(model, th, imu)
    with torch.inference_mode():
        ref = model(th, imu)
        eager = _rate(lambda: model(th, imu), pairs, min_s)
    fast_model = FastModel(model)
    out = fast_model(th, imu)
    fast = _rate(lambda: fast_model(th, imu), pairs, min_s)
    err = max(float((out[k].float() - ref[k]).abs().max() / ref[k].abs().max()) for k in ("t", "r", "L"))
    peak = gemm_bf16_gflops()
    return {"preset": preset_name, "input_size": [cfg.width, cfg.height], "pairs_per_call": pairs, "bf16": fast_model.bf16,
            "threads": torch.get_num_threads(), "eager_fp32_fps": round(eager, 3), "fast_fps": round(fast, 3),
            "fast_vs_fp32_max_rel_err": err, "gflop_per_frame": round(gflop, 4), "gemm_bf16_gflops": round(peak, 1),
            "roofline_fraction": round(fast * gflop / peak, 4)}
