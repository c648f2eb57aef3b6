"""Model configuration tree, the ``paper`` and ``compact`` presets, and the ablation variants.

Dimensions of ``paper`` follow DeepTIO (Saputra et al.) sections III-IV and the public Keras code:
two FlowNetSimple encoders through conv6 (1024 channels), average-pooled to 2048 features each, an
IMU LSTM of 256 units over 20 samples (5120 features), selective fusion over the 9216-d
concatenation, a 2-layer 512-unit pose LSTM and 128-64-3 heads with dropout 0.25.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from hybrid_tio.core.errors import ConfigError

FLOWNETS_CHANNELS: tuple[int, ...] = (64, 128, 256, 256, 512, 512, 512, 512, 1024)
"""Output channels of FlowNetSimple conv1, conv2, conv3, conv3_1, conv4, conv4_1, conv5, conv5_1, conv6."""


@dataclass
class EncoderConfig:
    """A FlowNetSimple-structured encoder (conv1 .. conv6) on a stacked image pair."""

    channels: list[int] = field(default_factory=lambda: list(FLOWNETS_CHANNELS))
    """Output channels of the nine conv layers conv1..conv6; paper: FlowNetS
    (64, 128, 256, 256, 512, 512, 512, 512, 1024)."""
    pooled_rows: int = 1
    """Rows of the average-pooling grid over the conv6 activation (paper: 1)."""
    pooled_cols: int = 2
    """Columns of the pooling grid; features = channels[-1] * rows * cols (paper: 1 x 2 -> 2048-d)."""


@dataclass
class ModelConfig:
    """One DeepTIO network (or its VINet teacher) and its covariance head."""

    preset: str = "paper"
    """Preset the tree was built from (``paper`` or ``compact``)."""
    variant: str = "all_sf"
    """Ablation variant, a key of ``VARIANTS``."""
    width: int = 464
    """Network input width, px (paper hand-held: 464)."""
    height: int = 348
    """Network input height, px (paper hand-held: 348)."""
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    """Thermal, hallucination and (teacher) visual encoders share this structure."""
    imu_samples: int = 20
    """IMU samples per frame pair, resampled chronologically between the two frame stamps (paper: 20)."""
    imu_hidden: int = 256
    """IMU LSTM hidden units (paper: 256); features = imu_samples * imu_hidden (5120)."""
    regressor_hidden: int = 512
    """Pose LSTM hidden units per layer (paper: 512)."""
    regressor_layers: int = 2
    """Pose LSTM layers (paper: 2)."""
    head_dims: list[int] = field(default_factory=lambda: [128, 64])
    """Hidden FC sizes of the translation, rotation and covariance heads (paper: 128, 64, then 3)."""
    dropout: float = 0.25
    """Dropout between FC layers of the heads (paper: 0.25)."""
    log_sigma_min: float = -7.0
    """Lower clamp of log L_ii of the Cholesky factor (log of m or rad); sigma >= e^-7 ~ 9e-4."""
    log_sigma_max: float = 2.0
    """Upper clamp of log L_ii (log of m or rad); sigma <= e^2 ~ 7.4."""
    imu_skip: bool = False
    """DeepTIO variants with the IMU: add a gated linear map of the normalised IMU window to the heads'
    translation and rotation, ``sigmoid(G f + c) * (W vec(imu) + b)`` with ``f`` the fused features (G zero and
    c = 3 at the start: open). W, b are a ridge fit on the training split, frozen (``hybrid_tio.learned.imu_prior``):
    a pair's rotation is nearly linear in its gyro samples (0.07 deg RMSE on validation), which the deep IMU branch
    learns slowly (1.4-2.4 deg after the paper-shaped training); the gate lets the fused features switch the prior
    off where the IMU window is wrong (clock offset, dropout: an ungated trained skip with IMU corruption reached
    4-4.6 deg against 1.2-1.4 without it; a gated trained one drifted and closed its gate).
    Off in ``paper``; the VINet teacher never has it (its visual features are what hallucination imitates)."""
    imu_skip_gate_rotation: bool = True
    """With ``imu_skip``: gate the prior's rotation too. False: rotation = the ungated prior + the regressor's
    residual (only translation is gated). With the gate, the shipped model scaled the prior's rotation by
    0.82-0.90 on foot and 0.54-0.71 on wheels on clean validation windows, and its rotation per pair was 5-9x
    worse than the prior's alone (``benchmarks/pose_error_parts.py``, the five validation sequences)."""


@dataclass(frozen=True)
class Variant:
    """Which features a variant fuses (thermal T, hallucinated RGB H, IMU I) and whether with SF."""

    thermal: bool
    halluc: bool
    imu: bool
    selective: bool
    doc: str


VARIANTS: dict[str, Variant] = {
    "thermal": Variant(True, False, False, False, "thermal only (paper Table I row 1)"),
    "imu": Variant(False, False, True, False, "IMU only"),
    "imu_thermal": Variant(True, False, True, False, "IMU + thermal, concatenation"),
    "imu_thermal_sf": Variant(True, False, True, True, "IMU + thermal, selective fusion"),
    "imu_halluc": Variant(False, True, True, False, "IMU + hallucinated RGB, concatenation"),
    "imu_halluc_sf": Variant(False, True, True, True, "IMU + hallucinated RGB, selective fusion"),
    "all": Variant(True, True, True, False, "IMU + thermal + hallucinated RGB, concatenation (paper: 52 M)"),
    "all_sf": Variant(
        True, True, True, True, "IMU + thermal + hallucinated RGB, selective fusion (DeepTIO, paper: 136 M)"
    ),
}
"""Ablation variants. Capacity matching (paper Table I: same mark, same capacity): a fused variant
with one visual encoder pools it over twice the rows, so the fused vector, the fusion masks and the
regressor have exactly the sizes of the three-modality model; only the absent encoder's weights go."""


def variant(name: str) -> Variant:
    """Look a variant up, with a clear error listing the valid names."""
    if name not in VARIANTS:
        raise ConfigError(f"unknown variant {name!r}; choose from {sorted(VARIANTS)}")
    return VARIANTS[name]


def paper() -> ModelConfig:
    """The paper's dimensions at the hand-held input size 464 x 348."""
    return ModelConfig()


def compact() -> ModelConfig:
    """CPU-trainable network at the simulator's compact size 128 x 96 (same structure, 1/8 widths)."""
    return ModelConfig(
        preset="compact",
        width=128,
        height=96,
        encoder=EncoderConfig(channels=[16, 32, 64, 64, 96, 96, 128, 128, 128]),
        imu_samples=20,
        imu_hidden=16,
        regressor_hidden=128,
        regressor_layers=2,
        head_dims=[64, 32],
        dropout=0.25,
        imu_skip=True,
    )


PRESETS = {"paper": paper, "compact": compact}
"""Preset name -> constructor."""


def preset(name: str, variant_name: str = "all_sf", size: tuple[int, int] | None = None) -> ModelConfig:
    """Model config for preset ``name`` and variant, optionally at another input size ``(W, H)`` px."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    variant(variant_name)
    cfg = dataclasses.replace(PRESETS[name](), variant=variant_name)
    if size is not None:
        cfg = dataclasses.replace(cfg, width=int(size[0]), height=int(size[1]))
    return cfg
