"""Inference benchmark: eager fp32 against the fast path, online (one pair per call) and batched, with
the measured GEMM peak, all in one process and interleaved so that every figure sees the same load.

One *round* feeds a fixed random sequence of ``pairs`` frame pairs, from a zero LSTM state, to four
paths: eager fp32 and the fast path, each once online (``pairs`` calls of one pair) and once batched
(one call of ``pairs`` pairs). Every path carries the pose-LSTM state from call to call, as
``hybrid_tio.learned.inference`` does along a sequence. After each round, bf16 GEMMs (fp32 where the
CPU has no native bf16) of ``GEMM_N``^3 run until they have taken a quarter of the time so far (on the same clock).

Per path: ``*_ms_per_pair_median`` and ``*_ms_per_pair_p95`` over all calls (a batched call's time
divided by its pairs), ``*_pairs_per_s`` = 1000 / median. Times are wall-clock (``clock="wall"``), or
the process's CPU time (``clock="cpu"``, single thread only): on a machine shared by more runnable
processes than cores, a call longer than a scheduler slice waits for the CPU for tens of ms, which
wall-clock charges to the model and CPU time does not. ``roofline_fraction`` = ``gflop_per_pair``
x fast pairs/s / median GEMM GFLOP/s. Accuracy: the largest relative error (max |a - b| / max |b|
over t, r, L) of the fast path against eager fp32, and of the fast path online against batched.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np
import torch

from hybrid_tio.core.errors import ConfigError
from hybrid_tio.learned.fast_path import FastModel, cpu_has_bf16
from hybrid_tio.learned.flops import gflop_per_pair
from hybrid_tio.learned.model import build
from hybrid_tio.learned.presets import ModelConfig, preset

GEMM_N = 2048
"""Side of the square matrices of the roofline GEMM."""
GEMM_SHARE = 0.25
"""Fraction of the run's time spent on roofline GEMMs."""
OUTPUTS = ("t", "r", "L")
"""Model outputs compared between paths."""

PairSequence = tuple[torch.Tensor, torch.Tensor]
"""(thermal (1, S, 2, H, W), imu (1, S, samples, 7))."""
PairPath = Callable[[PairSequence], tuple[dict[str, torch.Tensor], list[float]]]


CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}
"""Timers, s: wall-clock, or CPU time of this process (all its threads)."""


def _online(net: Callable, clock: Callable[[], float]) -> PairPath:
    """Feeds a sequence one pair per call, carrying the state; returns the outputs and per-call seconds."""
    def run(seq: PairSequence) -> tuple[dict[str, torch.Tensor], list[float]]:
        th, imu = seq
        state, outs, secs = None, [], []
        for k in range(th.shape[1]):
            t0 = clock()
            out = net(th[:, k:k + 1], imu[:, k:k + 1], state)
            secs.append(clock() - t0)
            state = out["state"]
            outs.append(out)
        return {key: torch.cat([o[key].float() for o in outs], 1) for key in OUTPUTS}, secs
    return run


def _batched(net: Callable, clock: Callable[[], float]) -> PairPath:
    """Feeds a whole sequence in one call from a zero state; returns the outputs and the time per pair."""
    def run(seq: PairSequence) -> tuple[dict[str, torch.Tensor], list[float]]:
        t0 = clock()
        out = net(*seq, None)
        dt = clock() - t0
        return {key: out[key].float() for key in OUTPUTS}, [dt / seq[0].shape[1]]
    return run


def _max_rel_err(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    return max(float((a[k] - b[k]).abs().max() / b[k].abs().max()) for k in OUTPUTS)


def _sig(x: float, digits: int = 4) -> float:
    """``x`` rounded to ``digits`` significant digits."""
    return float(f"{x:.{digits}g}")


def _latency(secs: list[float]) -> dict[str, float]:
    ms = 1e3 * np.asarray(secs)
    median = float(np.median(ms))
    return {"pairs_per_s": _sig(1e3 / median), "ms_per_pair_median": _sig(median),
            "ms_per_pair_p95": _sig(float(np.percentile(ms, 95))), "calls": int(len(ms))}


def gemm_dtype() -> torch.dtype:
    """bf16 where the CPU has it natively, else fp32 (the dtype the fast path computes in)."""
    return torch.bfloat16 if cpu_has_bf16() else torch.float32


def bench_inference(preset_name: str, size: tuple[int, int] | None = None, pairs: int = 8, min_s: float = 2.0,
                    min_rounds: int = 3, threads: int | None = None, seed: int = 0, pack: bool = True,
                    clock: str = "wall") -> dict:
    """Benchmark JSON for a preset (random weights: speed and numerics do not depend on training); see
    the module docstring. ``pairs`` = 1 measures the online paths only; ``pack=False`` times the fast
    path without its packed oneDNN kernels (bf16 and channels_last only); ``clock``: see the module doc."""
    if threads is not None:
        torch.set_num_threads(threads)
    res = bench_config(preset(preset_name, size=size), pairs, min_s, min_rounds, seed, pack, clock)
    return res | {"preset": preset_name}


def bench_config(cfg: ModelConfig, pairs: int, min_s: float, min_rounds: int, seed: int = 0, pack: bool = True,
                 clock: str = "wall") -> dict:
    """``bench_inference`` for any model config, at the current torch thread count."""
    if pairs < 1 or min_rounds < 1:
        raise ConfigError("pairs and min_rounds must be >= 1")
    if clock not in CLOCKS:
        raise ConfigError(f"unknown clock {clock!r}; choose from {sorted(CLOCKS)}")
    if clock == "cpu" and torch.get_num_threads() != 1:
        raise ConfigError(f"clock 'cpu' sums the CPU time of all threads: needs 1, not {torch.get_num_threads()}")
    timer = CLOCKS[clock]
    load_start = os.getloadavg()[0]
    torch.manual_seed(seed)
    eager = build(cfg).eval()
    fast_model = build(cfg)
    fast_model.load_state_dict(eager.state_dict())
    fast = FastModel(fast_model, pack=pack)
    g = torch.Generator().manual_seed(seed + 1)
    seq = (torch.randn(1, pairs, 2, cfg.height, cfg.width, generator=g),
           torch.randn(1, pairs, cfg.imu_samples, 7, generator=g))
    gflop = gflop_per_pair(eager, *seq)

    def eager_net(th, imu, state):
        with torch.inference_mode():
            return eager(th, imu, state)

    paths: dict[str, dict[str, PairPath]] = {"online": {"eager_fp32": _online(eager_net, timer),
                                                        "fast": _online(fast, timer)}}
    if pairs > 1:
        paths["batched"] = {"eager_fp32": _batched(eager_net, timer), "fast": _batched(fast, timer)}
    a, b = (torch.randn(GEMM_N, GEMM_N, dtype=gemm_dtype(), generator=g) for _ in range(2))
    torch.mm(a, b)
    outputs: dict[tuple[str, str], dict[str, torch.Tensor]] = {}
    secs: dict[tuple[str, str], list[float]] = {}
    gemm_gflops: list[float] = []
    gemm_s = 0.0
    for mode in paths.values():  # warm-up: first calls pack weights and allocate
        for run in mode.values():
            run(seq)
    t_start, rounds = timer(), 0
    while rounds < min_rounds or timer() - t_start < min_s:
        for mode, runs in paths.items():
            for name, run in runs.items():
                out, dt = run(seq)
                outputs.setdefault((mode, name), out)
                secs.setdefault((mode, name), []).extend(dt)
        while gemm_s < GEMM_SHARE * (timer() - t_start):  # the same clock, or CPU time never catches up
            t0 = timer()
            torch.mm(a, b)
            dt = timer() - t0
            gemm_s += dt
            gemm_gflops.append(2.0 * GEMM_N**3 / 1e9 / dt)
        rounds += 1
    peak = float(np.median(gemm_gflops))
    res: dict = {"preset": cfg.preset, "input_size": [cfg.width, cfg.height], "threads": torch.get_num_threads(),
                 "clock": clock,
                 "bf16": fast.bf16, "packed_modules": fast.packed_modules, "gflop_per_pair": _sig(gflop),
                 "rounds": rounds,
                 f"gemm_{str(gemm_dtype()).removeprefix('torch.')}_gflops_median": _sig(peak), "gemm_n": GEMM_N}
    for mode in paths:
        section: dict = {"pairs_per_call": 1 if mode == "online" else pairs}
        for name in paths[mode]:
            section.update({f"{name}_{k}": v for k, v in _latency(secs[(mode, name)]).items()})
        section["fast_speedup_vs_eager_fp32"] = _sig(section["fast_pairs_per_s"] / section["eager_fp32_pairs_per_s"], 3)
        section["roofline_fraction"] = _sig(gflop * section["fast_pairs_per_s"] / peak, 3)
        res[mode] = section
    res["fast_vs_eager_fp32_max_rel_err"] = _max_rel_err(outputs["online", "fast"], outputs["online", "eager_fp32"])
    if pairs > 1:
        for name in ("fast", "eager_fp32"):
            err = _max_rel_err(outputs["online", name], outputs["batched", name])
            res[f"{name}_online_vs_batched_max_rel_err"] = err
    res["load_average_1m"] = [round(load_start, 2), round(os.getloadavg()[0], 2)]
    return res
