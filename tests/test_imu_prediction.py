"""The IMU-predicted relative pose and its covariance against Monte Carlo (known answers)."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.conventions import GRAVITY, so3_exp
from hybrid_tio.factors.imu_prediction import predicted_relative_pose
from hybrid_tio.factors.preintegration import make_preintegration_params
from hybrid_tio.sim.inertial import ImuConfig, imu_sensor

RATE = 200.0
STEPS = 20  # 0.1 s
GYRO = np.array([0.3, -0.5, 1.2])
ACCEL = np.array([0.8, -0.4, 9.9])


def _pim(rng: np.random.Generator | None, sensor) -> gtsam.PreintegratedCombinedMeasurements:
    """Constant rates integrated over 0.1 s; with ``rng``, white noise at the sensor's densities."""
    pim = gtsam.PreintegratedCombinedMeasurements(make_preintegration_params(sensor, integration_sigma=1e-8),
                                                  gtsam.imuBias.ConstantBias())
    for _ in range(STEPS):
        g, a = GYRO.copy(), ACCEL.copy()
        if rng is not None:
            g += rng.normal(0, sensor.gyro_noise_density * np.sqrt(RATE), 3)
            a += rng.normal(0, sensor.accel_noise_density * np.sqrt(RATE), 3)
        pim.integrateMeasurement(a, g, 1.0 / RATE)
    return pim


def _cov_of(samples: list[np.ndarray]) -> np.ndarray:
    d = np.array(samples)
    return d.T @ d / len(d)


def _pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = so3_exp(rng.normal(0, 0.5, 3)), rng.normal(0, 1.0, 3)
    return T


def test_preintegration_noise_matches_monte_carlo():
    rng = np.random.default_rng(0)
    sensor = imu_sensor(ImuConfig(gyro_noise_density=2e-3, accel_noise_density=2e-2), RATE)  # large: beats rounding
    pose, vel, bias = _pose(rng), np.array([0.5, -0.2, 0.1]), gtsam.imuBias.ConstantBias()
    T0, cov = predicted_relative_pose(_pim(None, sensor), pose, vel, bias)
    noisy = [predicted_relative_pose(_pim(rng, sensor), pose, vel, bias)[0] for _ in range(3000)]
    errs = [gtsam.Pose3.Logmap(gtsam.Pose3(T0).between(gtsam.Pose3(T))) for T in noisy]
    mc = _cov_of(errs)
    # 3000 samples: a variance is known to ~2.6 %; translation also carries the rotation noise through dR
    np.testing.assert_allclose(np.diag(mc), np.diag(cov), rtol=0.12)
    assert np.linalg.norm(mc - cov) < 0.1 * np.linalg.norm(cov)


def test_state_uncertainty_propagates_like_monte_carlo():
    """Perturb key i, the previous key, its velocity and its bias by a correlated covariance: the spread
    of the predicted relative pose is J P J^T (plus the tiny preintegration noise)."""
    rng = np.random.default_rng(1)
    sensor = imu_sensor(ImuConfig(), RATE)
    pim = _pim(None, sensor)
    pose_i, pose_prev = _pose(rng), _pose(rng)
    vel = np.array([1.0, 0.3, -0.2])
    bias = gtsam.imuBias.ConstantBias(np.array([0.01, -0.02, 0.0]), np.array([1e-3, 0.0, -2e-3]))
    A = rng.normal(size=(21, 21)) * np.r_[[3e-3] * 6, [3e-3] * 6, [1e-2] * 3, [2e-2] * 3, [3e-3] * 3][:, None]
    P = A @ A.T / 21
    T0, cov = predicted_relative_pose(pim, pose_prev, vel, bias, pose_i=pose_i, joint_cov=P)
    _, noise_only = predicted_relative_pose(pim, pose_prev, vel, bias, pose_i=pose_i)
    L = np.linalg.cholesky(P)
    errs = []
    for _ in range(3000):
        x = L @ rng.standard_normal(21)
        Xi = gtsam.Pose3(pose_i).compose(gtsam.Pose3.Expmap(x[:6]))
        Xp = gtsam.Pose3(pose_prev).compose(gtsam.Pose3.Expmap(x[6:12]))
        b = gtsam.imuBias.ConstantBias(bias.accelerometer() + x[15:18], bias.gyroscope() + x[18:21])
        Tj = pim.predict(gtsam.NavState(Xp, vel + x[12:15]), b).pose()
        errs.append(gtsam.Pose3.Logmap(gtsam.Pose3(T0).between(Xi.between(Tj))))
    mc = _cov_of(errs)
    assert np.linalg.norm(mc - (cov - noise_only)) < 0.1 * np.linalg.norm(cov)
    np.testing.assert_allclose(np.diag(mc), np.diag(cov - noise_only), rtol=0.15)


def test_relative_pose_from_the_previous_key_ignores_its_absolute_position_and_yaw():
    """From the previous key itself, the prediction does not depend on where that key is or which way it
    faces (only on gravity's direction in it, its velocity and bias): those directions of P add nothing."""
    sensor = imu_sensor(ImuConfig(), RATE)
    pim = _pim(None, sensor)
    pose = np.eye(4)
    vel, bias = np.zeros(3), gtsam.imuBias.ConstantBias()
    P = np.zeros((15, 15))
    P[3:6, 3:6] = np.eye(3)  # 1 m of position uncertainty
    P[2, 2] = 1.0  # 1 rad of yaw (body z = world z here)
    _, with_p = predicted_relative_pose(pim, pose, vel, bias, joint_cov=P)
    _, without = predicted_relative_pose(pim, pose, vel, bias)
    np.testing.assert_allclose(with_p, without, atol=1e-9)
    P[0, 0] = 1e-4  # 0.01 rad of tilt does matter: gravity leaks into the translation by g dt^2 / 2 x tilt
    _, tilted = predicted_relative_pose(pim, pose, vel, bias, joint_cov=P)
    dt = STEPS / RATE
    expected = (0.5 * GRAVITY * dt**2 * 0.01) ** 2
    assert tilted[3:, 3:].trace() - without[3:, 3:].trace() == pytest.approx(expected, rel=1e-3)
