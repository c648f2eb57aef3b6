"""A model folder (``models/compact``, ``RUN/model``): what inference needs, nothing pickled.

Files: ``weights.safetensors`` (DeepTIO), ``teacher.safetensors`` (VINet, optional, for
``--mode vinet``), ``config.yaml`` (``BundleConfig``) and ``normalisation.json``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from torch import nn

from hybrid_tio.core.config_tree import load_yaml, save_yaml
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.learned import checkpoint, normalisation
from hybrid_tio.learned.dataset import DataConfig
from hybrid_tio.learned.model import build
from hybrid_tio.learned.normalisation import Normalisation
from hybrid_tio.learned.presets import ModelConfig


@dataclass
class BundleConfig:
    """How the shipped network is run."""

    model: ModelConfig = field(default_factory=ModelConfig)
    """The network."""
    data: DataConfig = field(default_factory=DataConfig)
    """Pair sub-sampling used in training (inference uses the first gap factor's stride)."""
    cov_scale: float = 1.0
    """Closed-form covariance recalibration s* = ANEES/d fitted on the validation split (never test)."""


def save_bundle(folder: str | Path, cfg: BundleConfig, model: nn.Module, norm: Normalisation,
                teacher: nn.Module | None = None) -> None:
    """Write a model folder (each file atomically)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    checkpoint.save_weights(folder / "weights.safetensors", model, cfg.model)
    if teacher is not None:
        checkpoint.save_weights(folder / "teacher.safetensors", teacher, cfg.model)
    normalisation.save(folder / "normalisation.json", norm)
    save_yaml(folder / "config.yaml", cfg)


def load_bundle(folder: str | Path, teacher: bool = False) -> tuple[BundleConfig, nn.Module, Normalisation]:
    """Read a model folder; ``teacher`` loads the VINet teacher instead of DeepTIO. Model in eval mode."""
    folder = Path(folder)
    if not (folder / "config.yaml").is_file():
        raise DataError(folder / "config.yaml", "not a model folder: config.yaml not found")
    try:
        cfg = load_yaml(folder / "config.yaml", BundleConfig)
    except ConfigError as exc:
        raise DataError(folder / "config.yaml", str(exc)) from None
    model = build(cfg.model, teacher=teacher)
    checkpoint.load_weights(folder / ("teacher.safetensors" if teacher else "weights.safetensors"), model, cfg.model)
    return cfg, model.eval(), normalisation.load(folder / "normalisation.json")
