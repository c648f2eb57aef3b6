"""Wheel preintegration and the wheel factor: closed-form motion and covariance, Monte-Carlo covariance,
offset sensitivity and whitened Jacobians."""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.conventions import NS_PER_S, inv_T, make_T, so3_exp
from hybrid_tio.core.sensors import WheelSensor
from hybrid_tio.core.sequence import WheelData
from hybrid_tio.factors.graph.sensor_config import WheelFactorConfig
from hybrid_tio.factors.graph.wheel_source import body_relative_pose, make_wheel_factor, wheel_noise
from hybrid_tio.factors.wheel_preintegration import WheelDelta, WheelNoise, integrate_segments, preintegrate
from tests.support.jacobians import assert_factor_jacobians, numerical_jacobian

X = gtsam.symbol_shorthand.X
WHITE = WheelNoise(speed_density=0.01, yaw_rate_density=0.02)


def _samples(v: float, w: float, rate_hz: float = 50.0, span_s: float = 3.0) -> WheelData:
    t = np.arange(0, int(span_s * rate_hz) + 1, dtype=np.int64) * int(NS_PER_S / rate_hz)
    return WheelData(t, np.full(len(t), v), np.full(len(t), w))


def test_straight_line_motion_and_closed_form_covariance():
    d = _samples(0.5, 0.0)
    t0, t1 = int(0.1 * NS_PER_S), int(1.1 * NS_PER_S)
    delta = preintegrate(d.stamps_ns, d.v, d.omega, t0, t1, WHITE)
    assert delta.theta == 0.0
    np.testing.assert_allclose(delta.p, [0.5, 0.0], atol=1e-15)
    T, dt, v = 1.0, 0.02, 0.5  # 50 segments of 20 ms
    qv, qw = WHITE.speed_density**2, WHITE.yaw_rate_density**2
    # heading noise of segment j moves y by v dt^2 (N - j - 1/2): sum = q v^2 (T^3/3 - T dt^2/12)
    expected = np.array([[qw * T, 0.0, v * qw * T**2 / 2],
                         [0.0, qv * T, 0.0],
                         [v * qw * T**2 / 2, 0.0, qw * v**2 * (T**3 / 3 - T * dt**2 / 12)]])
    np.testing.assert_allclose(delta.cov, expected, rtol=1e-10, atol=1e-20)


def test_constant_turn_is_the_exact_arc():
    v, w = 0.4, 0.5
    d = _samples(v, w)
    delta = preintegrate(d.stamps_ns, d.v, d.omega, int(0.5 * NS_PER_S), int(2.5 * NS_PER_S), WHITE)
    th = w * 2.0
    np.testing.assert_allclose(delta.theta, th, rtol=1e-14)
    np.testing.assert_allclose(delta.p, v / w * np.array([np.sin(th), 1.0 - np.cos(th)]), rtol=1e-13)
    np.testing.assert_allclose(delta.pose(), make_T(so3_exp([0.0, 0.0, th]), [*delta.p, 0.0]), atol=1e-15)


def test_end_stamps_between_samples_interpolate_linearly():
    t = np.array([0, 100_000_000], dtype=np.int64)  # speed ramps 0 -> 1 m/s over 0.1 s
    delta = preintegrate(t, np.array([0.0, 1.0]), np.zeros(2), 25_000_000, 75_000_000, WHITE)
    np.testing.assert_allclose(delta.p, [0.5 * 0.05, 0.0], rtol=1e-12)  # mean speed 0.5 m/s over 50 ms


def test_offset_sensitivity_equals_numerical_jacobian():
    rng = np.random.default_rng(3)
    dts, vs, ws = np.full(12, 0.02), 0.3 + 0.2 * rng.random(12), 0.8 * rng.standard_normal(12)
    _, _, _, S = integrate_segments(dts, vs, ws, WHITE)

    def end_state(offset: np.ndarray) -> np.ndarray:
        theta, p, _, _ = integrate_segments(dts, vs + offset[0], ws + offset[1], WHITE)
        return np.array([theta, *p])

    np.testing.assert_allclose(S, numerical_jacobian(end_state, np.zeros(2)), atol=1e-9)


def test_covariance_matches_monte_carlo_with_white_noise_and_slip():
    noise = WheelNoise(speed_density=0.02, yaw_rate_density=0.05, slip_speed_fraction=0.1,
                       slip_yaw_rate_fraction=0.05, slip_yaw_rate_per_speed=0.1)
    dts, vs, ws = np.full(10, 0.05), np.full(10, 0.6), np.full(10, 1.2)
    theta, p, cov, _ = integrate_segments(dts, vs, ws, noise)
    rng = np.random.default_rng(5)
    n = 6000
    sig_v, sig_w = 0.1 * 0.6, np.hypot(0.05 * 1.2, 0.1 * 0.6)  # slip: fraction of |v|, of |w| and per |v|
    white_v = noise.speed_density / np.sqrt(dts) * rng.standard_normal((n, 10))
    white_w = noise.yaw_rate_density / np.sqrt(dts) * rng.standard_normal((n, 10))
    v = vs + white_v + sig_v * rng.standard_normal((n, 1))
    w = ws + white_w + sig_w * rng.standard_normal((n, 1))
    ends = np.empty((n, 3))
    for i in range(n):
        th_i, p_i, _, _ = integrate_segments(dts, v[i], w[i], noise)
        ends[i] = th_i - theta, *(p_i - p)
    mc = np.cov(ends.T)
    sig = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(np.sqrt(np.diag(mc)), sig, rtol=0.03)  # standard error 0.9 %
    np.testing.assert_allclose(mc / np.outer(sig, sig), cov / np.outer(sig, sig), atol=0.03)  # standard error <= 0.013


def test_pose_covariance_is_gtsam_order_in_the_end_frame():
    cov = np.diag([1e-4, 4e-6, 9e-6])  # yaw, x, y of the start frame
    delta = WheelDelta(0, 1, np.pi / 2, np.array([0.0, 1.0]), cov, np.zeros((3, 2)))
    c6 = delta.pose_covariance(0.1, 0.2)
    # turned by 90 deg: start-frame x is end-frame -y, start-frame y is end-frame x
    np.testing.assert_allclose(c6, np.diag([0.01, 0.01, 1e-4, 9e-6, 4e-6, 0.04]), atol=1e-18)


def test_body_factor_is_zero_at_the_true_body_poses_and_has_correct_jacobians():
    h = 0.3
    T_body_base = make_T(np.eye(3), [0.05, 0.0, -h])
    d = _samples(0.4, 0.5)
    cfg = WheelFactorConfig(huber_k=None)
    delta = preintegrate(d.stamps_ns, d.v, d.omega, 0, int(NS_PER_S), wheel_noise(WheelSensor(50.0), cfg))
    T_rel, cov = body_relative_pose(delta, T_body_base, cfg)
    T_w_base0 = make_T(so3_exp([0.0, 0.0, 0.7]), [1.0, 2.0, 0.0])
    X0 = T_w_base0 @ inv_T(T_body_base)
    X1 = T_w_base0 @ delta.pose() @ inv_T(T_body_base)
    factor = make_wheel_factor(X(0), X(1), T_rel, cov, cfg)
    values = {X(0): gtsam.Pose3(X0), X(1): gtsam.Pose3(X1)}
    v = gtsam.Values()
    for key, pose in values.items():
        v.insert(key, pose)
    assert factor.error(v) < 1e-20
    tilted = {X(0): values[X(0)], X(1): gtsam.Pose3(X1).retract(np.array([0.01, -0.02, 0.03, 0.1, 0.05, -0.02]))}
    assert_factor_jacobians(factor, tilted)


def test_planar_prior_tightens_roll_pitch_and_height_only():
    d = _samples(0.4, 0.5)
    delta = preintegrate(d.stamps_ns, d.v, d.omega, 0, int(0.2 * NS_PER_S), WHITE)
    loose = body_relative_pose(delta, np.eye(4), WheelFactorConfig(planar_prior=False))[1]
    tight = body_relative_pose(delta, np.eye(4), WheelFactorConfig(planar_prior=True))[1]
    planar = [2, 3, 4]  # yaw, x, y
    np.testing.assert_allclose(tight[np.ix_(planar, planar)], loose[np.ix_(planar, planar)], atol=1e-18)
    np.testing.assert_allclose(np.diag(tight)[[0, 1, 5]], [2e-3**2] * 3, rtol=1e-6)
    np.testing.assert_allclose(np.diag(loose)[[0, 1, 5]], [1.0] * 3, rtol=1e-6)
