"""A model folder (``models/compact``, ``RUN/model``): what inference needs, nothing pickled.

Files: ``weights.safetensors`` (DeepTIO), ``teacher.safetensors`` (VINet, optional, for
``--mode vinet``), ``config.yaml`` (``BundleConfig``, read with YAML's safe loader) and ``normalisation.json``.
The covariance recalibration applied to a sequence is its platform's (``calibration``, fitted by
``hybrid-tio calibrate`` on the validation split) or else the global ``cov_scale`` (``cov_scale_for``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from torch import nn

from hybrid_tio.core.config_tree import from_dict, load_yaml, save_yaml
from hybrid_tio.core.errors import ConfigError, DataError
from hybrid_tio.learned import checkpoint, normalisation
from hybrid_tio.learned.dataset import DataConfig
from hybrid_tio.learned.model import build
from hybrid_tio.learned.normalisation import Normalisation
from hybrid_tio.learned.presets import ModelConfig

Criterion = Literal["anees", "coverage95", "goals"]
"""What a platform's closed-form scale does on its fit pairs: makes ANEES/6 = 1 (``anees``) or 95 % coverage = 0.95
(``coverage95``) exactly, or puts both in the middle of their goal intervals (``goals``: ``core.nees.goal_scale``)."""


@dataclass
class PlatformCalibration:
    """The closed-form covariance scale of one platform, fitted on the validation split only."""

    scale: float
    """s* of that platform's validation pairs by ``criterion`` (GTSAM tangent space, d = 6); multiplies the
    covariance."""
    pairs: int = 0
    """Number of relative-pose pairs it was fitted on."""
    sequences: list[str] = field(default_factory=list)
    """Names of the validation sequences it was fitted on."""
    graph_scale: float = 1.0
    """Extra multiplier on the (already recalibrated) covariance when ``run --mode graph`` fuses the network's
    relative poses. ``scale`` makes each pair's NEES right, but consecutive pairs' errors are correlated (the
    stateful pose LSTM, the shared IMU), so chained factors with per-pair covariances over-weight a common drift.
    Fitted by ``hybrid-tio calibrate`` on the validation split: the candidate of ``GRAPH_SCALES`` with the
    lowest geometric-mean graph ATE on that platform's sequences (1 = not fitted)."""
    graph_ate_m: dict[str, list[float]] = field(default_factory=dict)
    """The fit's record: candidate graph_scale -> graph ATE (m) of each of ``sequences``, in that order."""
    criterion: Criterion = "anees"
    """What ``scale`` does on those pairs (``learned.calibrate.scale_for``): ``anees`` (ANEES/d = 1), ``coverage95``
    (95 % coverage = 0.95) or ``goals`` (both in the middle of their goal intervals)."""
    axis_sigma: list[float] | None = None
    """Per-axis standard-deviation multipliers (6, the GTSAM tangent [rotation, translation] of the body relative
    pose), applied before ``scale``: ``C -> scale D C D`` with ``D = diag(axis_sigma)`` (``calibrated_covariance``),
    fitted by maximum likelihood on the same pairs (``eval.calibration.fit_recalibration``'s ``per_axis``); None:
    isotropic, ``C -> scale C``. The network's covariances are mis-shaped, not only mis-scaled: on the shipped
    model's validation pairs before recalibration the per-axis RMS of ``e / sigma`` was 0.17 / 0.12 / 0.15 (rotation)
    against 0.41 / 0.87 / 0.50 (translation) hand-held, and 0.05 / 0.04 / 0.08 against 0.59 / 0.14 / 0.04 on the
    robot, so that one scale leaves the coverage short where ANEES/6 is 1."""


@dataclass
class BundleConfig:
    """How the shipped network is run."""

    model: ModelConfig = field(default_factory=ModelConfig)
    """The network."""
    data: DataConfig = field(default_factory=DataConfig)
    """Pair sub-sampling used in training (inference uses the first gap factor's stride)."""
    cov_scale: float = 1.0
    """Closed-form covariance recalibration s* = ANEES/d fitted on the validation split (never test), all
    platforms pooled: the fallback for a platform without its own entry in ``calibration``."""
    calibration: dict[str, PlatformCalibration] = field(default_factory=dict)
    """Platform (``sequence.yaml``'s ``handheld`` or ``robot``) -> its own recalibration."""

    def __post_init__(self) -> None:
        self.calibration = {str(k): v if isinstance(v, PlatformCalibration)
                            else from_dict(PlatformCalibration, v, f"calibration.{k}")
                            for k, v in (self.calibration or {}).items()}
        for name, c in self.calibration.items():
            for key in ("scale", "graph_scale"):
                if not getattr(c, key) > 0:
                    raise ConfigError(f"calibration.{name}.{key} must be > 0, got {getattr(c, key)}")
            if c.axis_sigma is not None and (len(c.axis_sigma) != 6 or not all(v > 0 for v in c.axis_sigma)):
                raise ConfigError(f"calibration.{name}.axis_sigma must be 6 numbers > 0 or null, got {c.axis_sigma}")


def cov_scale_for(cfg: BundleConfig, platform: str) -> dict[str, str | float | list[float] | None]:
    """The recalibration a ``platform`` sequence gets: ``{platform, scale, axis_sigma, graph_scale, source}`` with
    source ``"platform"`` (its own fit) or ``"global"`` (no fit for it in ``calibration``: ``cov_scale``, isotropic,
    graph 1)."""
    own = cfg.calibration.get(platform)
    if own is not None:
        axes = None if own.axis_sigma is None else [float(v) for v in own.axis_sigma]
        return {"platform": platform, "scale": float(own.scale), "axis_sigma": axes,
                "graph_scale": float(own.graph_scale), "source": "platform"}
    return {"platform": platform, "scale": float(cfg.cov_scale), "axis_sigma": None, "graph_scale": 1.0,
            "source": "global"}


def calibrated_covariance(cov: np.ndarray, scale: float, axis_sigma: list[float] | np.ndarray | None,
                          undo: bool = False) -> np.ndarray:
    """``scale D cov D`` with ``D = diag(axis_sigma)`` (identity when None) for one (6,6) or many (N,6,6) GTSAM
    covariances ([rotation, translation]); ``undo``: the inverse map, ``D^-1 cov D^-1 / scale``."""
    d = np.ones(6) if axis_sigma is None else np.asarray(axis_sigma, dtype=np.float64)
    if undo:
        d, scale = 1.0 / d, 1.0 / scale
    return scale * np.asarray(cov, dtype=np.float64) * d[:, None] * d[None, :]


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
