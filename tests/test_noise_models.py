"""factors.noise_models: the Gaussian noise and its Huber wrapping, with exact values."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.factors.noise_models import gaussian_noise


def test_gaussian_noise_whitens_by_the_covariance_and_huber_is_linear_beyond_its_width():
    cov = np.array([[4.0, 0.0], [0.0, 0.25]])
    e = np.array([2.0, 1.0])  # whitened [1, 2], norm sqrt(5)
    plain = gaussian_noise(cov)
    assert not isinstance(plain, gtsam.noiseModel.Robust)
    np.testing.assert_allclose(plain.whiten(e), [1.0, 2.0], rtol=1e-12)
    r = np.sqrt(5.0)
    assert gaussian_noise(cov, huber_k=1.0).loss(r**2) == pytest.approx(r - 0.5, rel=1e-12)  # k r - k^2 / 2
    assert gaussian_noise(cov, huber_k=3.0).loss(r**2) == pytest.approx(r**2 / 2, rel=1e-12)  # inside: Gaussian
