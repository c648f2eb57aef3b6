"""Networks small enough for unit tests, with the same structure as the presets."""
from __future__ import annotations

from hybrid_tio.learned.presets import EncoderConfig, ModelConfig


def tiny_model_config(variant: str = "all_sf", width: int = 64, height: int = 48,
                      regressor_layers: int = 2) -> ModelConfig:
    """A ``variant`` network for ``width`` x ``height`` px images with a few channels per layer."""
    return ModelConfig(preset="test", variant=variant, width=width, height=height,
                       encoder=EncoderConfig(channels=[4, 4, 8, 8, 8, 8, 8, 8, 8], pooled_rows=1, pooled_cols=1),
                       imu_samples=5, imu_hidden=4, regressor_hidden=8, regressor_layers=regressor_layers,
                       head_dims=[8], dropout=0.0)
