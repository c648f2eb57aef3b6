"""IMU corruptions of training cuts, so that the network must read its images (``TrainConfig.imu_augment``).

* Modality dropout: in a fraction ``dropout`` of the cuts every IMU window is replaced by the training
  mean window (zero after normalisation, the dt channel included): that cut's motion is in the images
  only, and selective fusion learns to switch to them.
* Clock offset: in a fraction ``offset_fraction`` of the cuts the IMU windows are read ``u`` s later on
  the IMU clock, ``u`` uniform in [-``offset_max_s``, ``offset_max_s``] (the paper's misaligned
  sequences carry 1-2 s offsets); the labels stay on the camera's frames.

Draws come from the generator the caller passes (derived from the seed, stage, epoch and step), so a
resumed run repeats an uninterrupted one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_tio.core.conventions import NS_PER_S


@dataclass
class ImuAugmentConfig:
    """How often and how much the IMU windows of training cuts are corrupted (0 = never)."""

    dropout: float = 0.0
    """Fraction of cuts whose IMU windows carry nothing (the normalised training mean, 0)."""
    offset_fraction: float = 0.0
    """Fraction of cuts whose IMU windows are read with a clock offset."""
    offset_max_s: float = 2.0
    """Largest |offset|, s."""

    def active(self) -> bool:
        return self.dropout > 0 or self.offset_fraction > 0


@dataclass
class ImuCorruption:
    """The draw for one batch of ``n`` cuts."""

    dropped: np.ndarray
    """(n,) bool: cuts whose IMU windows are zeroed after normalisation."""
    shift_ns: np.ndarray
    """(n,) int64: clock offset added to every IMU window stamp of the cut, ns."""


def draw(cfg: ImuAugmentConfig, n: int, rng: np.random.Generator) -> ImuCorruption:
    """Which of ``n`` cuts are dropped and by how much each is shifted."""
    dropped = rng.random(n) < cfg.dropout
    shifted = rng.random(n) < cfg.offset_fraction
    offsets = rng.uniform(-cfg.offset_max_s, cfg.offset_max_s, n)
    return ImuCorruption(dropped, np.where(shifted, np.rint(offsets * NS_PER_S), 0).astype(np.int64))


def drop(imu: np.ndarray, dropped: np.ndarray) -> np.ndarray:
    """Normalised IMU windows (N, S, samples, 7) with the ``dropped`` cuts set to 0 (a copy)."""
    out = imu.copy()
    out[dropped] = 0.0
    return out
