"""IMU synthesis (hybrid_tio.sim.inertial): consistency with the trajectory, noise and bias statistics."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_tio.core.conventions import GRAVITY, GRAVITY_W, R_from_euler, so3_exp, so3_log
from hybrid_tio.sim.foot import GaitConfig, simulate_gait
from hybrid_tio.sim.inertial import ImuConfig, ideal_imu, imu_from_trajectory, imu_sensor
from hybrid_tio.sim.motion import PoseSpline, WalkerConfig, generate_walker, walk_straight


def _strapdown_rk4(traj, t0, t1, rate_hz):
    """RK4 strapdown from the true initial state using the IMU sampled at steps and midpoints."""
    h = 1.0 / rate_hz
    n = int(round((t1 - t0) * rate_hz))
    ts = t0 + np.arange(2 * n + 1) * h / 2
    gyro, acc = ideal_imu(traj, ts)
    k0 = traj.kinematics([t0])
    R, v, p = k0.R[0], k0.v[0], k0.p[0]

    def f(R, v, w, a):  # derivative of (R, v, p): omega (body) for R, specific force for v
        return w, R @ a + GRAVITY_W, v

    for i in range(n):
        w0, a0 = gyro[2 * i], acc[2 * i]
        wm, am = gyro[2 * i + 1], acc[2 * i + 1]
        w1, a1 = gyro[2 * i + 2], acc[2 * i + 2]
        k1 = f(R, v, w0, a0)
        R2 = R @ so3_exp(k1[0] * h / 2)
        k2 = f(R2, v + k1[1] * h / 2, wm, am)
        R3 = R @ so3_exp(k2[0] * h / 2)
        k3 = f(R3, v + k2[1] * h / 2, wm, am)
        R4 = R @ so3_exp(k3[0] * h)
        k4 = f(R4, v + k3[1] * h, w1, a1)
        p = p + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        R = R @ so3_exp(h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]))
    return R, v, p, traj.kinematics([t0 + n * h])


def test_static_imu_measures_plus_g_up():
    t = np.arange(0, 2.0, 0.01)
    spl = PoseSpline.from_samples(t, np.tile([1.0, 2.0, 1.4], (len(t), 1)), np.zeros((len(t), 3)))
    g, a = ideal_imu(spl, t)
    assert np.all(g == 0)
    np.testing.assert_array_equal(a, np.tile([0.0, 0.0, GRAVITY], (len(t), 1)))
    # tilted by 90 deg roll: gravity reaction along body +y... (R^T [0,0,g])
    tilted = PoseSpline.from_samples(t, np.zeros((len(t), 3)), np.tile([np.pi / 2, 0, 0.3], (len(t), 1)))
    _, a = ideal_imu(tilted, t)
    f_b = R_from_euler([np.pi / 2, 0, 0.3]).T @ [0, 0, GRAVITY]
    np.testing.assert_allclose(a, np.tile(f_b, (len(t), 1)), atol=1e-12)
    np.testing.assert_allclose(a[0], [0, GRAVITY, 0], atol=1e-12)


@pytest.mark.parametrize("which,rate_hz", [("walker", 200.0), ("foot", 2000.0)])
def test_integrating_ideal_imu_reproduces_the_trajectory(which, rate_hz):
    corners = np.array([[0, 0], [15, 0], [15, 6], [0, 6]], float)
    walk = generate_walker(corners, 24.0, WalkerConfig(), np.random.default_rng(2))
    traj = walk.body if which == "walker" else simulate_gait(walk.ground, GaitConfig(), np.random.default_rng(1))
    R, v, p, truth = _strapdown_rk4(traj, 1.0, 21.0, rate_hz)  # the foot: swing-to-stance kinks and 40 Hz shocks
    assert np.linalg.norm(so3_log(truth.R[0].T @ R)) < np.deg2rad(0.01)
    assert np.linalg.norm(v - truth.v[0]) < 1e-3
    assert np.linalg.norm(p - truth.p[0]) < 0.01


def test_noise_and_bias_statistics():
    spl = walk_straight(400.0, 1.0, hold_s=400.0)  # standing still the whole time
    t = np.arange(0, 400.0, 0.005)
    cfg = ImuConfig()
    imu = imu_from_trajectory(spl, t, cfg, np.random.default_rng(0),
                              initial_bias=([0.01, -0.02, 0.03], [0.1, 0.2, -0.3]))
    np.testing.assert_allclose(imu.gyro_bias[0], [0.01, -0.02, 0.03])
    np.testing.assert_allclose(imu.accel_bias[0], [0.1, 0.2, -0.3])
    ideal_g, ideal_a = ideal_imu(spl, t)
    ng = imu.gyro - ideal_g - imu.gyro_bias
    na = imu.accel - ideal_a - imu.accel_bias
    np.testing.assert_allclose(ng.std(axis=0), cfg.gyro_noise_density * np.sqrt(200.0), rtol=0.02)
    np.testing.assert_allclose(na.std(axis=0), cfg.accel_noise_density * np.sqrt(200.0), rtol=0.02)
    step_std = np.sqrt(0.005)  # random-walk std per 5 ms sample
    np.testing.assert_allclose(np.diff(imu.gyro_bias, axis=0).std(axis=0), cfg.gyro_random_walk * step_std, rtol=0.02)
    np.testing.assert_allclose(np.diff(imu.accel_bias, axis=0).std(axis=0), cfg.accel_random_walk * step_std, rtol=0.02)


def test_initial_biases_are_drawn_per_sequence_and_ideal_is_exact():
    spl = walk_straight(5.0, 1.0)
    t = np.arange(0, 5.0, 0.005)
    b = [imu_from_trajectory(spl, t, ImuConfig(), np.random.default_rng(s)).gyro_bias[0] for s in range(200)]
    assert np.std(b) == pytest.approx(ImuConfig().gyro_bias_sigma, rel=0.1)
    ideal = imu_from_trajectory(spl, t)
    g, a = ideal_imu(spl, t)
    assert np.array_equal(ideal.gyro, g) and np.array_equal(ideal.accel, a) and not ideal.gyro_bias.any()
    with pytest.raises(ValueError, match="rng"):
        imu_from_trajectory(spl, t, ImuConfig())


def test_saturation_clips_and_sensor_description():
    spl = walk_straight(5.0, 1.0)
    t = np.arange(0, 5.0, 0.005)
    cfg = ImuConfig(saturation_accel=5.0)
    imu = imu_from_trajectory(spl, t, cfg, np.random.default_rng(0))
    assert imu.accel.max() == 5.0
    s = imu_sensor(cfg, 200.0)
    assert s.rate_hz == 200.0 and s.gyro_noise_density == cfg.gyro_noise_density and s.saturation_accel == 5.0
    np.testing.assert_array_equal(s.T_body_sensor, np.eye(4))
