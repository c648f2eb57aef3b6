"""Priors that start or restart the smoother: zero error at the state, information = inverse covariance, exact
Jacobians; the first keyframe's state and prior covariances from a still or moving start."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.errors import ConfigError
from hybrid_tio.core.sequence import ImuData
from hybrid_tio.factors.graph.fusion import initial_state
from hybrid_tio.factors.graph_config import PriorConfig, graph_config_from_params
from hybrid_tio.factors.smoother import B, KeyState, V, X, prior_factors, state_values
from tests.support.jacobians import assert_factor_jacobians, factor_jacobians


def _spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    A = rng.normal(size=(n, n)) * scale
    return A @ A.T + scale**2 * np.eye(n)


def test_priors_at_their_state_and_away_from_it(rng):
    T = np.eye(4)
    T[:3, :3] = gtsam.Rot3.Expmap(rng.normal(size=3)).matrix()
    T[:3, 3] = rng.normal(size=3)
    bias = gtsam.imuBias.ConstantBias(rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.01)
    state = KeyState(0, T, rng.normal(size=3), bias)
    covs = [_spd(rng, 6, 0.1), _spd(rng, 3, 0.2), _spd(rng, 6, 0.01)]
    graph = prior_factors(7, state, *covs)
    values = state_values(7, state)
    assert graph.size() == 3 and graph.error(values) < 1e-30  # Pose3 round trip: zero up to rounding
    at_state = {X(7): values.atPose3(X(7)), V(7): values.atVector(V(7)), B(7): values.atConstantBias(B(7))}
    for i, cov in enumerate(covs):
        (A,), _ = factor_jacobians(graph.at(i), at_state)
        np.testing.assert_allclose(A.T @ A, np.linalg.inv(cov), rtol=1e-9)  # whitened: information matrix
    moved = {X(7): at_state[X(7)].retract(rng.normal(size=6) * 0.2), V(7): at_state[V(7)] + rng.normal(size=3),
             B(7): at_state[B(7)].retract(rng.normal(size=6) * 0.1)}
    for i in range(3):
        assert_factor_jacobians(graph.at(i), moved)


def _still_imu(rng: np.random.Generator, n: int = 200) -> ImuData:
    stamps = np.arange(n, dtype=np.int64) * 5_000_000  # 200 Hz
    gyro = np.array([1e-3, -2e-3, 3e-3]) + rng.normal(0.0, [1e-3, 2e-3, 4e-3], (n, 3))
    accel = np.array([0.1, -0.2, 9.8]) + rng.normal(0.0, 0.01, (n, 3))
    return ImuData(stamps, gyro, accel)


def test_a_still_start_measures_the_gyro_bias_and_its_standard_error(rng):
    imu = _still_imu(rng)
    cfg = PriorConfig(init_window_s=0.5, gyro_bias_from_still_start=True)
    state, _, _, bias_cov, static = initial_state(imu, np.ones(len(imu), bool), 0, cfg)
    window = imu.gyro[:101]  # 0 .. 0.5 s inclusive at 200 Hz
    assert static
    np.testing.assert_allclose(state.bias.gyroscope(), window.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(np.diag(bias_cov)[3:], window.var(axis=0, ddof=1) / 101, rtol=1e-12)
    np.testing.assert_allclose(np.diag(bias_cov)[:3], cfg.accel_bias_sigma**2, rtol=1e-15)


def test_a_moving_start_or_the_default_keeps_the_turn_on_spread(rng):
    imu = _still_imu(rng)
    cfg = PriorConfig(gyro_bias_from_still_start=True)
    moving = initial_state(imu, np.zeros(len(imu), bool), 0, cfg)
    assert not moving[4] and not moving[0].bias.gyroscope().any()
    np.testing.assert_allclose(np.diag(moving[3])[3:], cfg.gyro_bias_sigma**2, rtol=1e-15)
    default = initial_state(imu, np.ones(len(imu), bool), 0, PriorConfig())
    assert default[4] and default[0].bias.gyroscope().any()  # the mean is still measured
    np.testing.assert_allclose(np.diag(default[3])[3:], cfg.gyro_bias_sigma**2, rtol=1e-15)


def test_switches_pass_the_positive_check():
    assert graph_config_from_params({"prior.gyro_bias_from_still_start": True}).prior.gyro_bias_from_still_start
    with pytest.raises(ConfigError, match=r"prior\.rot_sigma_rad = 0\.0: must be > 0"):
        graph_config_from_params({"prior.rot_sigma_rad": 0.0})
