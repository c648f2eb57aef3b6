"""Fast inference path: packed oneDNN modules compute what the eager model computes, online (one pair
per call, state carried) equals batched, and ``bench inference`` reports what its fields say."""
from __future__ import annotations

import copy
import dataclasses
import math

import pytest
import torch
from click.testing import CliRunner
from torch import nn

from hybrid_tio.core.errors import ConfigError
from hybrid_tio.learned.bench import bench_config
from hybrid_tio.learned.fast_path import FastModel, PackedConv2d, PackedLinear, PackedLSTM, SharedInputStacks
from hybrid_tio.learned.model import DeepTIO, build
from tests.support.models import tiny_model_config

S = 5
"""Pairs in the test sequence."""


@pytest.fixture(scope="module")
def eager() -> DeepTIO:
    torch.manual_seed(0)
    return build(tiny_model_config()).eval()


def _sequence(cfg, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
    g = torch.Generator().manual_seed(seed)
    h = torch.randn(cfg.regressor_layers, 1, cfg.regressor_hidden, generator=g)
    th = torch.randn(1, S, 2, cfg.height, cfg.width, generator=g)
    return th, torch.randn(1, S, cfg.imu_samples, 7, generator=g), (h, 0.5 * h)


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.float() - b).abs().max() / b.abs().max())


def _online(net, th, imu, state):
    outs = []
    for k in range(th.shape[1]):
        out = net(th[:, k:k + 1], imu[:, k:k + 1], state)
        state = out["state"]
        outs.append(out)
    return {key: torch.cat([o[key].float() for o in outs], 1) for key in ("t", "r", "L")}, state


def test_every_conv_linear_and_lstm_is_packed_and_activations_fused(eager):
    fast = FastModel(copy.deepcopy(eager), bf16=False)
    kinds = (nn.Conv2d, nn.Linear, nn.LSTM)
    convs = sum(isinstance(m, nn.Conv2d) for m in eager.modules())
    heads = [sum(isinstance(m, nn.Linear) for m in h.modules()) for h in (eager.regressor.trans, eager.regressor.rot,
                                                                          eager.regressor.cov)]
    assert convs == 2 * 9 and heads == [2, 2, 2] and fast.shared_groups == 2  # the encoders, and the heads
    expected = sum(isinstance(m, kinds) for m in eager.modules()) - convs // 2 - 2 * 2
    assert fast.packed_modules == expected
    assert not any(isinstance(m, kinds + (nn.LeakyReLU, nn.ReLU)) for m in fast.model.modules())
    packed = [m for m in fast.model.modules() if isinstance(m, (PackedConv2d, PackedLinear, PackedLSTM))]
    assert len(packed) == expected
    fused = [m for m in packed if isinstance(m, PackedConv2d) and m.post[0] == "leaky_relu"]
    assert len(fused) == 9 and [m.geometry[3] for m in fused] == [1] + [2] * 8  # groups: encoder k = group k


def test_shared_encoders_give_each_encoder_its_own_output(eager):
    th, _, _ = _sequence(eager.cfg)
    pair6 = th.flatten(0, 1).repeat_interleave(3, dim=1)
    with torch.inference_mode():
        ref = [eager.thermal.encoder(pair6), eager.halluc.encoder(pair6)]
        shared = SharedInputStacks([eager.thermal.encoder.net, eager.halluc.encoder.net])
        assert shared.output(pair6, 1).shape == ref[1].shape  # any order; the stack runs once per input
        assert shared._left == 1
        torch.testing.assert_close(shared.output(pair6, 0), ref[0], rtol=1e-5, atol=1e-6)
        assert shared._input is None  # dropped once both encoders fetched their share
        torch.testing.assert_close(shared.output(pair6, 1), ref[1], rtol=1e-5, atol=1e-6)


def test_shared_heads_are_block_diagonal_and_give_each_head_its_output():
    torch.manual_seed(3)
    heads = [nn.Sequential(nn.Linear(6, 5), nn.ReLU(), nn.Linear(5, 4), nn.ReLU(), nn.Linear(4, n)) for n in (3, 3, 21)]
    shared = SharedInputStacks(heads)
    second = shared.net[2]
    assert second.weight.shape == (12, 15) and torch.count_nonzero(second.weight[:4, 5:]) == 0  # off-block zeros
    h = torch.randn(2, 7, 6)
    with torch.no_grad():
        for k, head in enumerate(heads):
            torch.testing.assert_close(shared.output(h, k), head(h), rtol=1e-6, atol=1e-6)
    assert not SharedInputStacks.compatible([heads[0], nn.Sequential(nn.Linear(7, 5), nn.ReLU())])


@pytest.mark.parametrize("bf16, tol", [(False, 1e-5), (True, 2e-2)])
def test_fast_path_matches_eager_fp32_with_a_carried_state(eager, bf16, tol):
    th, imu, state = _sequence(eager.cfg)
    with torch.inference_mode():
        ref = eager(th, imu, state)
    fast = FastModel(copy.deepcopy(eager), bf16=bf16)
    out = fast(th, imu, state)
    for k in ("t", "r", "L"):
        assert out[k].dtype == torch.float32
        assert _rel(out[k], ref[k]) < tol, k
    assert _rel(out["state"][0], ref["state"][0]) < tol
    if bf16:
        assert not torch.equal(out["t"], ref["t"])  # bf16 really ran


@pytest.mark.parametrize("bf16, tol", [(False, 1e-5), (True, 1e-2)])
def test_online_one_pair_per_call_equals_batched_for_the_same_sequence(eager, bf16, tol):
    th, imu, state = _sequence(eager.cfg)
    fast = FastModel(copy.deepcopy(eager), bf16=bf16)
    batched = fast(th, imu, state)
    online, last = _online(fast, th, imu, state)
    for k in ("t", "r", "L"):
        assert _rel(online[k], batched[k].float()) < tol, k
    assert _rel(last[1], batched["state"][1].float()) < tol
    # the state matters: restarting it at every call gives other poses
    restarted = torch.cat([fast(th[:, k:k + 1], imu[:, k:k + 1], state)["t"] for k in range(S)], 1)
    assert _rel(restarted[:, 1:], batched["t"][:, 1:]) > 10 * tol


@pytest.mark.parametrize("bf16, tol", [(False, 1e-5), (True, 2e-2)])
def test_fast_path_computes_the_imu_skip(bf16, tol):
    cfg = dataclasses.replace(tiny_model_config(), imu_skip=True)
    torch.manual_seed(0)
    net = build(cfg).eval()
    nn.init.normal_(net.imu_skip.weight, std=0.3)
    nn.init.normal_(net.skip_gate.weight, std=0.3)
    th, imu, state = _sequence(cfg)
    with torch.inference_mode():
        ref = net(th, imu, state)
    fast = FastModel(copy.deepcopy(net), bf16=bf16)
    assert isinstance(fast.model.imu_skip, PackedLinear) and isinstance(fast.model.skip_gate, PackedLinear)
    out = fast(th, imu, state)
    for k in ("t", "r", "L"):
        assert _rel(out[k], ref[k]) < tol, k


def test_unpacked_fast_path_keeps_the_eager_modules(eager):
    fast = FastModel(copy.deepcopy(eager), bf16=False, pack=False)
    assert fast.packed_modules == 0 and not fast.shared_groups
    assert any(isinstance(m, nn.LSTM) for m in fast.model.modules())
    th, imu, state = _sequence(eager.cfg)
    with torch.inference_mode():
        ref = eager(th, imu, state)
    assert _rel(fast(th, imu, state)["t"], ref["t"]) < 1e-5


def test_bench_reports_medians_per_pair_for_online_and_batched():
    res = bench_config(tiny_model_config(), pairs=3, min_s=0.0, min_rounds=2)
    assert res["rounds"] == 2 and res["packed_modules"] > 0
    online, batched = res["online"], res["batched"]
    peak = res["gemm_bfloat16_gflops_median"] if res["bf16"] else res["gemm_float32_gflops_median"]
    assert online["pairs_per_call"] == 1 and batched["pairs_per_call"] == 3
    assert online["fast_calls"] == online["eager_fp32_calls"] == 2 * 3  # every pair of every round, one call each
    assert batched["fast_calls"] == batched["eager_fp32_calls"] == 2
    for section in (online, batched):
        for name in ("fast", "eager_fp32"):
            assert section[f"{name}_ms_per_pair_p95"] >= section[f"{name}_ms_per_pair_median"] > 0
            rate = 1e3 / section[f"{name}_ms_per_pair_median"]
            assert math.isclose(section[f"{name}_pairs_per_s"], rate, rel_tol=1e-3)
        achieved = res["gflop_per_pair"] * section["fast_pairs_per_s"]
        assert math.isclose(section["roofline_fraction"], achieved / peak, rel_tol=1e-2)
    assert res["eager_fp32_online_vs_batched_max_rel_err"] < 1e-5
    assert res["fast_online_vs_batched_max_rel_err"] < 1e-2 and res["fast_vs_eager_fp32_max_rel_err"] < 2e-2
    assert len(res["load_average_1m"]) == 2


def test_bench_with_one_pair_measures_the_online_paths_only():
    res = bench_config(tiny_model_config(), pairs=1, min_s=0.0, min_rounds=1)
    assert "batched" not in res and res["online"]["fast_calls"] == 1


def test_bench_inference_cli_prints_named_fields_per_pair():
    from hybrid_tio.app.cli import cli

    res = CliRunner().invoke(cli, ["bench", "inference", "--help"])
    assert res.exit_code == 0 and "--pairs" in res.output and "--threads" in res.output and "--no-pack" in res.output


def test_cpu_clock_needs_one_thread():
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        with pytest.raises(ConfigError, match="needs 1, not 2"):
            bench_config(tiny_model_config(), pairs=1, min_s=0.0, min_rounds=1, clock="cpu")
        torch.set_num_threads(1)
        assert bench_config(tiny_model_config(), pairs=1, min_s=0.0, min_rounds=1, clock="cpu")["clock"] == "cpu"
    finally:
        torch.set_num_threads(threads)
