"""Network structure: paper parameter counts, capacity-matched variants, shapes, stateful LSTM, bounded covariance."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from hybrid_tio.learned.encoders import KERNELS, FlowNetSEncoder, GridPool
from hybrid_tio.learned.model import DeepTIO, VINet, build, count_params
from hybrid_tio.learned.presets import FLOWNETS_CHANNELS, VARIANTS, preset
from tests.support.models import tiny_model_config


def flownets_conv6_params() -> int:
    c_in, n = 6, 0
    for c, k in zip(FLOWNETS_CHANNELS, KERNELS):
        n += c_in * c * k * k + c
        c_in = c
    return n


@pytest.fixture(scope="module")
def paper_models():
    torch.manual_seed(0)
    return {v: build(preset("paper", v)) for v in ("all_sf", "all", "imu_thermal_sf", "imu_halluc_sf")}


def test_paper_parameter_counts(paper_models):
    enc = flownets_conv6_params()
    assert 14.5e6 < enc < 14.7e6  # field notes: ~14.6 M per encoder through conv6
    m = paper_models["all_sf"]
    assert count_params(m.thermal) == enc and count_params(m.halluc) == enc
    assert count_params(m.fusion) == 9216 * 9216
    assert m.fusion.dims == [2048, 2048, 5120]
    assert 135e6 < count_params(m) < 138e6  # paper: ~136 M
    assert 51e6 < count_params(paper_models["all"]) < 53e6  # paper: ~52 M without fusion
    assert count_params(m) - count_params(paper_models["all"]) == 9216 * 9216


def test_two_modality_variants_match_fusion_and_regressor(paper_models):
    full = paper_models["all_sf"]
    for name in ("imu_thermal_sf", "imu_halluc_sf"):
        m = paper_models[name]
        assert m.fusion.out_dim == 9216
        assert count_params(m.fusion) == count_params(full.fusion)
        assert count_params(m.regressor) == count_params(full.regressor)
        assert count_params(full) - count_params(m) == flownets_conv6_params()


def test_every_variant_runs_and_has_its_modalities():
    for name, v in VARIANTS.items():
        m = DeepTIO(tiny_model_config(name, 128, 96)).eval()
        out = m(torch.randn(2, 3, 2, 96, 128), torch.randn(2, 3, 5, 7))
        assert out["t"].shape == (2, 3, 3) and out["r"].shape == (2, 3, 3) and out["L"].shape == (2, 3, 6, 6)
        assert (m.thermal is not None) == v.thermal and (m.halluc is not None) == v.halluc
        assert (m.imu is not None) == v.imu
        masks = out["masks"]
        if v.selective:
            assert torch.all((masks > 0) & (masks < 1))
        else:
            assert torch.all(masks == 1)


def test_pose_lstm_is_stateful():
    torch.manual_seed(1)
    m = DeepTIO(tiny_model_config()).eval()
    th, imu = torch.randn(1, 6, 2, 48, 64), torch.randn(1, 6, 5, 7)
    whole = m(th, imu)
    first = m(th[:, :3], imu[:, :3])
    second = m(th[:, 3:], imu[:, 3:], first["state"])
    torch.testing.assert_close(torch.cat([first["t"], second["t"]], 1), whole["t"], rtol=1e-5, atol=1e-6)
    fresh = m(th[:, 3:], imu[:, 3:])
    assert not torch.allclose(fresh["t"], second["t"])  # the carried state matters


def test_covariance_is_bounded_and_lower_triangular():
    cfg = tiny_model_config()
    from hybrid_tio.learned.covariance import cholesky_from_params
    p = torch.tensor([[1e4, -1e4, 0.0, 3.0, -3.0, 50.0] + list(np.arange(15.0))])
    L, ld = cholesky_from_params(p, cfg.log_sigma_min, cfg.log_sigma_max)
    assert torch.all(torch.triu(L[0], 1) == 0)
    d = torch.diagonal(L[0])
    assert torch.all(d >= np.exp(cfg.log_sigma_min) - 1e-12) and torch.all(d <= np.exp(cfg.log_sigma_max) + 1e-9)
    torch.testing.assert_close(torch.log(d), ld[0])
    # row-major strict lower triangle
    assert L[0, 1, 0] == 0.0 and L[0, 2, 0] == 1.0 and L[0, 2, 1] == 2.0 and L[0, 5, 4] == 14.0
    sign, logdet = torch.linalg.slogdet(L[0])  # |Sigma| = prod(L_ii)^2 > 0 and finite
    assert sign == 1 and torch.isfinite(logdet)
    torch.testing.assert_close(logdet, ld[0].sum())


def test_vinet_teacher_features_match_hallucination_grid():
    cfg = tiny_model_config()
    t, s = VINet(cfg).eval(), DeepTIO(cfg).eval()
    a_v = t.visual_features(torch.randn(1, 2, 6, 48, 64))
    a_h = s.hallucinate(torch.randn(1, 2, 2, 48, 64))
    assert a_v.shape == a_h.shape == (1, 2, 8)


def test_imu_skip_adds_a_gated_linear_map_of_the_imu_window_and_starts_at_zero():
    """Contract: ``imu_skip`` adds ``sigmoid(G f + c) * (W vec(imu) + b)`` to [t, r]; W, b zero at the start, so a
    new model computes what the same weights compute without it; a closed gate removes it; variants without the
    IMU have none; the paper preset is off."""
    base = tiny_model_config()
    torch.manual_seed(0)
    plain = build(base).eval()
    skip = build(dataclasses.replace(base, imu_skip=True)).eval()
    missing, unexpected = skip.load_state_dict(plain.state_dict(), strict=False)
    assert sorted(missing) == ["imu_skip.bias", "imu_skip.weight", "skip_gate.bias", "skip_gate.weight"]
    assert not unexpected
    torch.testing.assert_close(torch.sigmoid(skip.skip_gate.bias), torch.full((6,), 0.9526), atol=1e-4, rtol=0)
    g = torch.Generator().manual_seed(3)
    th, imu = torch.randn(2, 3, 2, 48, 64, generator=g), torch.randn(2, 3, 5, 7, generator=g)
    with torch.no_grad():
        a, b = plain(th, imu), skip(th, imu)
        torch.testing.assert_close(a["t"], b["t"])
        torch.testing.assert_close(a["r"], b["r"])
        W = torch.randn(6, 35, generator=g)
        skip.imu_skip.weight.copy_(W)
        skip.imu_skip.bias.fill_(0.5)
        skip.skip_gate.bias.copy_(torch.tensor([30.0, 0.0, -30.0, 30.0, 0.0, -30.0]))  # gates 1, 1/2, 0
        c = skip(th, imu)
    lin = (imu.flatten(2) @ W.T + 0.5) * torch.tensor([1.0, 0.5, 0.0, 1.0, 0.5, 0.0])
    torch.testing.assert_close(c["t"] - a["t"], lin[..., :3], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(c["r"] - a["r"], lin[..., 3:], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(c["L"], a["L"])  # the covariance head is untouched
    assert build(dataclasses.replace(base, variant="thermal", imu_skip=True)).imu_skip is None
    assert not preset("paper").imu_skip and preset("compact").imu_skip
    assert not hasattr(build(dataclasses.replace(base, imu_skip=True), teacher=True), "imu_skip")


def test_imu_skip_without_a_rotation_gate_adds_the_whole_prior_rotation():
    """Contract: ``imu_skip_gate_rotation=False`` gates only translation (a 3-output gate); the prior's rotation
    is added whole, whatever the gate's bias."""
    base = dataclasses.replace(tiny_model_config(), imu_skip=True)
    torch.manual_seed(0)
    gated, ungated = build(base).eval(), build(dataclasses.replace(base, imu_skip_gate_rotation=False)).eval()
    assert ungated.skip_gate.out_features == 3 and gated.skip_gate.out_features == 6
    g = torch.Generator().manual_seed(4)
    th, imu = torch.randn(2, 3, 2, 48, 64, generator=g), torch.randn(2, 3, 5, 7, generator=g)
    W = torch.randn(6, 35, generator=g)
    with torch.no_grad():
        shared = {k: v for k, v in gated.state_dict().items() if not k.startswith("skip_gate")}
        ungated.load_state_dict(shared, strict=False)
        zero = ungated(th, imu)
        ungated.imu_skip.weight.copy_(W)
        ungated.imu_skip.bias.fill_(-0.25)
        ungated.skip_gate.bias.copy_(torch.tensor([30.0, 0.0, -30.0]))  # translation gates 1, 1/2, 0
        out = ungated(th, imu)
    lin = imu.flatten(2) @ W.T - 0.25
    torch.testing.assert_close(out["t"] - zero["t"], lin[..., :3] * torch.tensor([1.0, 0.5, 0.0]), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(out["r"] - zero["r"], lin[..., 3:], rtol=1e-5, atol=1e-5)


def test_wrong_input_size_is_a_clear_error():
    m = DeepTIO(tiny_model_config())
    with pytest.raises(ValueError, match="input is 32x48 px but the model was built for 64x48 px"):
        m(torch.randn(1, 1, 2, 48, 32), torch.randn(1, 1, 5, 7))


def test_grid_pool_equals_adaptive_avg_pool():
    x = torch.randn(2, 3, 6, 8)
    for rows, cols in [(1, 2), (2, 2), (3, 3)]:
        torch.testing.assert_close(GridPool(8, 6, rows, cols)(x),
                                   torch.nn.functional.adaptive_avg_pool2d(x, (rows, cols)).flatten(1))


def test_encoder_rejects_wrong_depth():
    with pytest.raises(ValueError, match="needs 9 channel counts"):
        FlowNetSEncoder([8, 8])


def test_gradients_reach_the_encoders_even_with_large_activations():
    # a regression test: unstandardised features of a large scale saturated the pose LSTM's first layer,
    # which then passed exactly zero gradient to the fusion and the encoders
    torch.manual_seed(3)
    m = DeepTIO(tiny_model_config()).train()
    with torch.no_grad():
        for conv in m.thermal.encoder.net[::2]:
            conv.weight.mul_(8.0)
    out = m(torch.randn(2, 3, 2, 48, 64), torch.randn(2, 3, 5, 7))
    (out["t"].sum() + out["r"].sum()).backward()
    for p in (m.thermal.encoder.net[0].weight, m.imu.lstm.weight_ih_l0, m.regressor.lstm.weight_ih_l0,
              m.fusion.masks.weight):
        assert p.grad is not None and float(p.grad.abs().sum()) > 1e-6
