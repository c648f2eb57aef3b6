"""Optical-flow pre-training of the FlowNetS encoders: the honest replacement of the paper's
FlowNetSimple initialisation (FlowNet weights cannot be downloaded here).

The simulator knows depth and motion, so it gives exact optical flow. Fresh scenes (seeds apart from
any suite: ``FLOW_SEED_BASE``) are built with ``hybrid_tio.sim``; a walker moves through each; pairs of
thermal frames ``gap_s`` apart (the network's pair spacing) are rendered with the simulator's thermal
camera model, and ``hybrid_tio.sim.flow.flow_between`` gives the flow from frame 0 to frame 1.
The encoder gets one 3x3 flow-prediction head on each of conv3_1, conv4_1, conv5_1 and conv6
(FlowNet's multi-scale supervision, without its refinement decoder); the loss is the masked mean
end-point error (px at full resolution) of each level against the average-pooled true flow, with
FlowNet's level weights. Only the encoder weights are kept (``flow.safetensors``); they initialise
Ψ_T, Ψ_H and, unless it has its own, the teacher's Ψ_V. With ``rgb_epochs`` a second encoder is pre-trained the
same way on the RGB camera's frames of the same walks (its own intrinsics and mount; ``flow_rgb.safetensors``),
and initialises Ψ_V: the thermal encoder, run on RGB, gave a teacher that ignored its images. Thermal frames are
normalised as the run's later stages normalise them when that mode
needs no statistics (``per_frame``, ``highpass``); a ``global`` run normalises each pair by its own mean/std, since
training-split statistics do not exist yet at this stage.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybrid_tio.learned.encoders import FlowNetSEncoder
from hybrid_tio.learned.normalisation import ThermalMode, frame_normalised

FLOW_SEED_BASE = 7_000_000
"""Seeds of the pre-training scenes (far from the suites' seeds)."""
LEVELS: tuple[int, ...] = (3, 5, 7, 8)
"""Indices (0-based) of conv3_1, conv4_1, conv5_1 and conv6 among the nine encoder convolutions."""
LEVEL_WEIGHTS: tuple[float, ...] = (0.32, 0.08, 0.02, 0.01)
"""FlowNet's loss weights of those levels (finest first)."""


@dataclass
class FlowPretrainConfig:
    """Flow pre-training data and optimisation."""

    scenarios: list[str] = field(default_factory=lambda: ["corridor", "office", "library", "apartment", "storage"])
    """Simulator scenarios, one fresh scene each."""
    pairs_per_scene: int = 48
    """Frame pairs rendered per scene."""
    gap_s: float = 0.2
    """Time between the two frames of a pair, s (the network's ~5 fps pairs)."""
    spacing_s: float = 0.5
    """Time between consecutive pairs along the walk, s."""
    epochs: int = 4
    """Passes over the pairs (0 skips the stage)."""
    rgb_epochs: int = 0
    """Passes of the RGB encoder's pre-training over RGB pairs of the same walks (0: none; the teacher's Ψ_V then
    starts from the thermal encoder)."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch: int = 8
    """Pairs per step."""


def render_flow_pairs(
    cfg: FlowPretrainConfig,
    width: int,
    height: int,
    seed: int,
    thermal_mode: ThermalMode = "global",
    rgb_norm: Callable[[np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pairs, flow (M, 2, H, W) px, valid (M, 1, H, W) float32). Thermal (``rgb_norm`` None): pairs
    (M, 2, H, W) float32 normalised as ``thermal_mode`` (module docstring). RGB: the RGB camera's frames of the
    same walks, uint8 (2, H, W, 3) -> float32 (2, 3, H, W) by ``rgb_norm`` (the run's ``Normalisation.rgb``),
    pairs (M, 6, H, W)."""
    from hybrid_tio.sim.config import CameraRigConfig, SimConfig
    from hybrid_tio.sim.flow import flow_between
    from hybrid_tio.sim.motion import generate_walker
    from hybrid_tio.sim.raycast import cast
    from hybrid_tio.sim.rgb_camera import RgbCamera
    from hybrid_tio.sim.scene import build_scene
    from hybrid_tio.sim.simulate import camera_sensors
    from hybrid_tio.sim.thermal_camera import ThermalCamera

    pairs, flows, valids = [], [], []
    for k, scenario in enumerate(cfg.scenarios):
        s = FLOW_SEED_BASE + 1000 * seed + k
        sim = SimConfig(
            scenario=scenario, seed=s, cameras=dataclasses.replace(CameraRigConfig(), width=width, height=height)
        )
        rng = np.random.default_rng(s)
        duration = 1.0 + cfg.pairs_per_scene * cfg.spacing_s
        scene = build_scene(scenario, rng, sim.scene)
        route = scene.route(rng, length_m=2.0 * duration + 10.0, clearance_m=sim.route_clearance_m)
        body = generate_walker(route, duration, dataclasses.replace(sim.walker, start_hold_s=0.0), rng).body
        thermal_sensor, rgb_sensor = camera_sensors(sim)
        sensor = thermal_sensor if rgb_norm is None else rgb_sensor
        thermal = ThermalCamera(sim.thermal, sensor, rng, duration) if rgb_norm is None else None
        rgb = RgbCamera(sim.rgb, sensor, rng, "benign", 0.0) if rgb_norm is not None else None
        for i in range(cfg.pairs_per_scene):
            t0 = 0.5 + i * cfg.spacing_s
            T0, T1 = (P @ sensor.T_body_sensor for P in body.poses(np.array([t0, t0 + cfg.gap_s])))
            frames = []
            for t, T in ((t0, T0), (t0 + cfg.gap_s, T1)):
                hit = cast(scene, T, sensor.K, width, height, t)
                frames.append(thermal.render(t, hit, scene, 0.0) if thermal else rgb.render(t, hit, scene))
            pair = np.stack(frames)
            flow, valid = flow_between(scene, T0, T1, sensor.K, width, height, t0)
            if rgb_norm is not None:
                pairs.append(rgb_norm(pair).reshape(6, height, width))
            elif thermal_mode == "global":
                pair = pair.astype(np.float32)
                pairs.append((pair - pair.mean()) / max(float(pair.std()), 1.0))
            else:
                pairs.append(frame_normalised(pair, thermal_mode))
            flows.append(np.moveaxis(flow, -1, 0))
            valids.append(valid[None].astype(np.float32))
    return np.stack(pairs).astype(np.float32), np.stack(flows), np.stack(valids)


class FlowHeads(nn.Module):
    """3x3 convolutions predicting (du, dv) in px at each supervised level of a FlowNetS encoder."""

    def __init__(self, channels: list[int]):
        super().__init__()
        self.heads = nn.ModuleList(nn.Conv2d(channels[i], 2, 3, 1, 1) for i in LEVELS)

    def forward(self, encoder: FlowNetSEncoder, x: torch.Tensor) -> list[torch.Tensor]:
        feats, out = [], x
        layers = list(encoder.net)
        for i in range(len(layers) // 2):
            out = layers[2 * i + 1](layers[2 * i](out))
            if i in LEVELS:
                feats.append(out)
        return [h(f) for h, f in zip(self.heads, feats)]


def multiscale_epe(preds: list[torch.Tensor], flow: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Weighted masked mean end-point error over the levels; targets are area-averaged valid flow."""
    loss = flow.new_zeros(())
    for w, p in zip(LEVEL_WEIGHTS, preds):
        size = p.shape[-2:]
        num = F.adaptive_avg_pool2d(flow * valid, size)
        den = F.adaptive_avg_pool2d(valid, size)
        m = (den > 0.5).float()
        target = num / den.clamp_min(1e-6)
        epe = torch.linalg.vector_norm(p - target, dim=1, keepdim=True)
        loss = loss + w * (epe * m).sum() / m.sum().clamp_min(1.0)
    return loss


def pretrain_encoder(
    encoder: FlowNetSEncoder,
    channels: list[int],
    data: tuple[np.ndarray, np.ndarray, np.ndarray],
    cfg: FlowPretrainConfig,
    seed: int,
    on_epoch=None,
) -> list[float]:
    """Train ``encoder`` (+ throw-away heads) on flow pairs (thermal (M, 2, H, W), each frame fed to the three
    channels of its half as the later stages do, or RGB (M, 6, H, W)); returns the mean loss of each epoch."""
    pairs, flow, valid = (torch.from_numpy(a) for a in data)
    torch.manual_seed(seed)
    heads = FlowHeads(channels)
    opt = torch.optim.Adam(list(encoder.parameters()) + list(heads.parameters()), lr=cfg.lr)
    losses = []
    for epoch in range(cfg.epochs):
        order = torch.from_numpy(np.random.default_rng([seed, epoch]).permutation(len(pairs)))
        ep = []
        for k in range(0, len(order) - cfg.batch + 1, cfg.batch):
            idx = order[k : k + cfg.batch]
            x = pairs[idx] if pairs.shape[1] == 6 else pairs[idx].repeat_interleave(3, dim=1)
            loss = multiscale_epe(heads(encoder, x), flow[idx], valid[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            ep.append(float(loss.detach()))
        losses.append(float(np.mean(ep)))
        if on_epoch:
            on_epoch(epoch, losses[-1])
    return losses
