"""DeepTIO (thermal + hallucinated RGB + IMU, selective fusion, stateful LSTM, learned covariance),
its ablation variants, and the VINet teacher (RGB + IMU) that the hallucination encoder imitates.

Inputs (all normalised by ``hybrid_tio.learned.normalisation``):
* ``thermal`` (N, S, 2, H, W): S consecutive pairs of single-channel frames (k-1, k); each frame is
  duplicated to 3 channels inside the model, as in the paper, giving the 6-channel FlowNetS input.
* ``rgb`` (N, S, 6, H, W): RGB pairs for the teacher.
* ``imu`` (N, S, samples, 7): gyro, accel, dt resampled chronologically between the two stamps.
Outputs per pair: ``t`` (m) and ``r`` (Euler rad) of the thermal (or RGB) camera's relative pose
``T_{k-1}^-1 T_k``, and the Cholesky factor ``L`` of its covariance in ``[t, euler]`` space.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from hybrid_tio.learned.covariance import cholesky_from_params
from hybrid_tio.learned.encoders import FlowNetSEncoder, GridPool, ImuEncoder, conv_output_size
from hybrid_tio.learned.fusion import ConcatFusion, SelectiveFusion
from hybrid_tio.learned.presets import ModelConfig, variant
from hybrid_tio.learned.regressor import LstmState, PoseRegressor


def standardise(a: torch.Tensor) -> torch.Tensor:
    """Zero-mean, unit-variance feature vector (a layer norm without parameters).

    Applied to every modality's feature vector before fusion: our encoders train from scratch (no
    FlowNet weights), and unbounded activation scales saturated the fusion sigmoids and the pose
    LSTM's first layer, which then passed no gradient to the encoders. It adds no weight, so the
    parameter counts stay the paper's.
    """
    return F.layer_norm(a, a.shape[-1:])


SKIP_GATE_BIAS = 3.0
"""Initial bias of the IMU skip's gate: sigmoid(3) = 0.95, open, until the fused features learn to close it."""


def _duplicate_pair(x: torch.Tensor) -> torch.Tensor:
    """(M, 2, H, W) single-channel pair -> (M, 6, H, W) with each frame repeated on 3 channels."""
    return x.repeat_interleave(3, dim=1)


class VisualBranch(nn.Module):
    """FlowNetS encoder plus grid pooling to the feature vector (a_T, a_H or a_V)."""

    def __init__(self, cfg: ModelConfig, rows: int):
        super().__init__()
        self.encoder = FlowNetSEncoder(cfg.encoder.channels)
        w6, h6 = conv_output_size(cfg.width, cfg.height)
        self.pool = GridPool(w6, h6, rows, cfg.encoder.pooled_cols)
        self.teacher_pool = GridPool(w6, h6, cfg.encoder.pooled_rows, cfg.encoder.pooled_cols)
        self.out_dim = self.encoder.out_channels * rows * cfg.encoder.pooled_cols

    def forward(self, pair6: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(M, 6, H, W) -> (features for fusion, features on the teacher's pooling grid), standardised."""
        f = self.encoder(pair6)
        return standardise(self.pool(f)), standardise(self.teacher_pool(f))


def _check_input(cfg: ModelConfig, x: torch.Tensor, what: str) -> None:
    if x.shape[-1] != cfg.width or x.shape[-2] != cfg.height:
        raise ValueError(
            f"{what} input is {x.shape[-1]}x{x.shape[-2]} px but the model was built for {cfg.width}x{cfg.height} px"
        )


class DeepTIO(nn.Module):
    """DeepTIO and its variants (``cfg.variant``)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        v = variant(cfg.variant)
        self.v = v
        rows = cfg.encoder.pooled_rows * (2 if (v.thermal != v.halluc and v.imu) else 1)
        dims: list[int] = []
        self.thermal = VisualBranch(cfg, rows) if v.thermal else None
        self.halluc = VisualBranch(cfg, rows) if v.halluc else None
        self.imu = ImuEncoder(cfg.imu_samples, cfg.imu_hidden) if v.imu else None
        for branch in (self.thermal, self.halluc, self.imu):
            if branch is not None:
                dims.append(branch.out_dim)
        self.fusion = SelectiveFusion(dims) if v.selective else ConcatFusion(dims)
        self.regressor = PoseRegressor(
            self.fusion.out_dim, cfg.regressor_hidden, cfg.regressor_layers, cfg.head_dims, cfg.dropout
        )
        self.imu_skip = nn.Linear(cfg.imu_samples * 7, 6) if (cfg.imu_skip and v.imu) else None
        gated = 6 if cfg.imu_skip_gate_rotation else 3
        self.skip_gate = nn.Linear(self.fusion.out_dim, gated) if self.imu_skip is not None else None
        if self.imu_skip is not None:
            nn.init.zeros_(self.imu_skip.weight)
            nn.init.zeros_(self.imu_skip.bias)
            nn.init.zeros_(self.skip_gate.weight)
            nn.init.constant_(self.skip_gate.bias, SKIP_GATE_BIAS)

    def forward(
        self, thermal: torch.Tensor, imu: torch.Tensor, state: LstmState | None = None
    ) -> dict[str, torch.Tensor | LstmState]:
        """See the module docstring. Returns t, r, L, log_diag, masks, a_H_teacher_grid, state."""
        _check_input(self.cfg, thermal, "thermal")
        N, S = thermal.shape[:2]
        feats: list[torch.Tensor] = []
        out: dict = {}
        if self.thermal is not None or self.halluc is not None:
            pair6 = _duplicate_pair(thermal.flatten(0, 1))
            if self.thermal is not None:
                feats.append(self.thermal(pair6)[0])
            if self.halluc is not None:
                a_h, a_h_teacher = self.halluc(pair6)
                feats.append(a_h)
                out["a_H"] = a_h_teacher.unflatten(0, (N, S))
        if self.imu is not None:
            feats.append(standardise(self.imu(imu.flatten(0, 1))))
        fused, masks = self.fusion(feats)
        t, r, p, state = self.regressor(fused.unflatten(0, (N, S)), state)
        if self.imu_skip is not None:
            gate = torch.sigmoid(self.skip_gate(fused).float()).unflatten(0, (N, S))
            if gate.shape[-1] == 3:  # rotation ungated: the regressor learns a residual on the prior's rotation
                gate = torch.cat([gate, torch.ones_like(gate)], -1)
            skip = gate * self.imu_skip(imu.flatten(2)).float()
            t, r = t.float() + skip[..., :3], r.float() + skip[..., 3:]
        L, log_diag = cholesky_from_params(p.float(), self.cfg.log_sigma_min, self.cfg.log_sigma_max)
        out.update(t=t.float(), r=r.float(), L=L, log_diag=log_diag, masks=masks.unflatten(0, (N, S)), state=state)
        return out

    def hallucinate(self, thermal: torch.Tensor) -> torch.Tensor:
        """Ψ_H features on the teacher's grid, (N, S, d), for the hallucination stage."""
        if self.halluc is None:
            raise ValueError(f"variant {self.cfg.variant!r} has no hallucination encoder")
        _check_input(self.cfg, thermal, "thermal")
        N, S = thermal.shape[:2]
        return self.halluc(_duplicate_pair(thermal.flatten(0, 1)))[1].unflatten(0, (N, S))


class VINet(nn.Module):
    """VINet teacher with a FlowNetS visual encoder Ψ_V (paper III-A): RGB pair + IMU LSTM,
    concatenation, and the same stateful regressor and heads."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.visual = VisualBranch(cfg, cfg.encoder.pooled_rows)
        self.imu = ImuEncoder(cfg.imu_samples, cfg.imu_hidden)
        self.fusion = ConcatFusion([self.visual.out_dim, self.imu.out_dim])
        self.regressor = PoseRegressor(
            self.fusion.out_dim, cfg.regressor_hidden, cfg.regressor_layers, cfg.head_dims, cfg.dropout
        )

    def visual_features(self, rgb: torch.Tensor) -> torch.Tensor:
        """a_V (N, S, d) from RGB pairs (N, S, 6, H, W)."""
        _check_input(self.cfg, rgb, "rgb")
        N, S = rgb.shape[:2]
        return self.visual(rgb.flatten(0, 1))[1].unflatten(0, (N, S))

    def forward(
        self, rgb: torch.Tensor, imu: torch.Tensor, state: LstmState | None = None
    ) -> dict[str, torch.Tensor | LstmState]:
        a_v = self.visual_features(rgb)
        N, S = rgb.shape[:2]
        fused, _ = self.fusion([a_v.flatten(0, 1), standardise(self.imu(imu.flatten(0, 1)))])
        t, r, p, state = self.regressor(fused.unflatten(0, (N, S)), state)
        L, log_diag = cholesky_from_params(p.float(), self.cfg.log_sigma_min, self.cfg.log_sigma_max)
        return dict(t=t.float(), r=r.float(), L=L, log_diag=log_diag, a_V=a_v, state=state)


def build(cfg: ModelConfig, teacher: bool = False) -> nn.Module:
    """DeepTIO (or the VINet teacher when ``teacher``) for ``cfg``."""
    return VINet(cfg) if teacher else DeepTIO(cfg)


def count_params(model: nn.Module) -> int:
    """Number of weights (all parameters)."""
    return sum(p.numel() for p in model.parameters())
