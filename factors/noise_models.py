"""Noise models shared by the graph's factors."""
from __future__ import annotations

import gtsam
import numpy as np


def gaussian_noise(cov: np.ndarray, huber_k: float | None = None) -> gtsam.noiseModel.Base:
    """Gaussian noise of covariance ``cov`` (the factor's error units squared), wrapped in a Huber kernel of width
    ``huber_k`` on the whitened error (None: plain Gaussian)."""
    noise: gtsam.noiseModel.Base = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, float))
    if huber_k is None:
        return noise
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(huber_k), noise)
