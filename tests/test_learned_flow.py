"""Flow pre-training: simulated ground-truth flow pairs, the multi-scale EPE loss, and a learning step."""
from __future__ import annotations

import numpy as np
import torch

from hybrid_tio.learned.encoders import FlowNetSEncoder
from hybrid_tio.learned.flow_pretrain import (
    LEVEL_WEIGHTS,
    FlowHeads,
    FlowPretrainConfig,
    multiscale_epe,
    pretrain_encoder,
    render_flow_pairs,
)
from hybrid_tio.learned.normalisation import PER_FRAME_CLIP

CH = [4, 4, 8, 8, 8, 8, 8, 8, 8]


def test_multiscale_epe_known_values():
    flow = torch.zeros(1, 2, 48, 64)
    flow[:, 0], flow[:, 1] = 3.0, 4.0
    valid = torch.ones(1, 1, 48, 64)
    sizes = [(6, 8), (3, 4), (2, 2), (1, 1)]
    zeros = [torch.zeros(1, 2, *s) for s in sizes]
    torch.testing.assert_close(multiscale_epe(zeros, flow, valid), torch.tensor(5.0 * sum(LEVEL_WEIGHTS)))
    exact = [torch.stack([torch.full(s, 3.0), torch.full(s, 4.0)])[None] for s in sizes]
    torch.testing.assert_close(multiscale_epe(exact, flow, valid), torch.tensor(0.0))
    # invalid pixels carry no weight: garbage flow where valid = 0 changes nothing
    valid[..., :, 32:] = 0
    flow[..., :, 32:] = 100.0
    left = multiscale_epe([torch.zeros(1, 2, *s) for s in sizes[:2]], flow, valid)
    torch.testing.assert_close(left, torch.tensor(5.0 * sum(LEVEL_WEIGHTS[:2])))


def test_heads_follow_the_encoder_levels():
    preds = FlowHeads(CH)(FlowNetSEncoder(CH), torch.zeros(2, 6, 48, 64))
    assert [tuple(p.shape) for p in preds] == [(2, 2, 6, 8), (2, 2, 3, 4), (2, 2, 2, 2), (2, 2, 1, 1)]


def test_rendered_pairs_have_simulated_flow():
    cfg = FlowPretrainConfig(scenarios=["corridor"], pairs_per_scene=2)
    pairs, flow, valid = render_flow_pairs(cfg, 64, 48, seed=0)
    assert pairs.shape == (2, 2, 48, 64) and flow.shape == (2, 2, 48, 64) and valid.shape == (2, 1, 48, 64)
    np.testing.assert_allclose(pairs.reshape(2, -1).mean(1), 0.0, atol=1e-4)
    assert valid.mean() > 0.3 and np.all(np.isfinite(flow)) and np.all(flow[valid[:, [0, 0]] == 0] == 0)
    again = render_flow_pairs(cfg, 64, 48, seed=0)
    np.testing.assert_array_equal(again[1], flow)  # deterministic


def test_rendered_pairs_follow_a_statistics_free_thermal_mode():
    """highpass / per_frame runs pre-train on frames normalised as their later stages see them: each frame
    centred on its own median, same flow as the global run's pairs."""
    cfg = FlowPretrainConfig(scenarios=["corridor"], pairs_per_scene=2)
    pairs, flow, _ = render_flow_pairs(cfg, 64, 48, seed=0, thermal_mode="highpass")
    np.testing.assert_allclose(np.median(pairs.reshape(4, -1), axis=1), 0.0, atol=1e-6)
    assert np.abs(pairs).max() <= PER_FRAME_CLIP
    np.testing.assert_array_equal(flow, render_flow_pairs(cfg, 64, 48, seed=0)[1])


def test_rgb_pairs_come_from_the_rgb_camera_of_the_same_walks():
    """RGB pairs: both frames' three channels stacked (6, H, W) through the given normalisation, the RGB camera's
    own flow (another mount and field of view than the thermal camera), deterministic."""
    cfg = FlowPretrainConfig(scenarios=["corridor"], pairs_per_scene=2)

    def norm(img: np.ndarray) -> np.ndarray:
        assert img.shape == (2, 48, 64, 3) and img.dtype == np.uint8
        return np.moveaxis((img.astype(np.float32) - 100.0) / 50.0, -1, -3)

    pairs, flow, valid = render_flow_pairs(cfg, 64, 48, seed=0, rgb_norm=norm)
    assert pairs.shape == (2, 6, 48, 64) and flow.shape == (2, 2, 48, 64) and valid.shape == (2, 1, 48, 64)
    assert pairs.std() > 0.05 and valid.mean() > 0.3 and np.all(np.isfinite(flow))
    thermal_flow = render_flow_pairs(cfg, 64, 48, seed=0)[1]
    assert not np.allclose(flow, thermal_flow)
    np.testing.assert_array_equal(render_flow_pairs(cfg, 64, 48, seed=0, rgb_norm=norm)[0], pairs)


def test_pretraining_reduces_the_loss_on_a_constant_shift():
    rng = np.random.default_rng(0)
    tex = rng.normal(size=(16, 48, 70)).astype(np.float32)
    pairs = np.stack([tex[:, :, 2:66], tex[:, :, 0:64]], axis=1)  # content moves +2 px in x
    flow = np.zeros((16, 2, 48, 64), np.float32)
    flow[:, 0] = 2.0
    valid = np.ones((16, 1, 48, 64), np.float32)
    cfg = FlowPretrainConfig(epochs=6, batch=4, lr=3e-3)
    enc = FlowNetSEncoder(CH)
    before = [p.detach().clone() for p in enc.parameters()]
    losses = pretrain_encoder(enc, CH, (pairs, flow, valid), cfg, seed=0)
    assert losses[-1] < 0.5 * losses[0]
    assert any(not torch.equal(a, b) for a, b in zip(before, enc.parameters()))
