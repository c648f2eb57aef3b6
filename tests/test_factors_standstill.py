"""Stationarity of keyframe intervals and the standstill factors (exact values)."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.sensors import WheelSensor
from hybrid_tio.core.sequence import ImuData, WheelData
from hybrid_tio.factors.graph_config import StandstillConfig
from hybrid_tio.factors.standstill import (
    imu_still_mask,
    interval_fraction,
    runs_of,
    shrink_runs,
    standstill_factors,
    still_intervals,
    wheel_still_intervals,
)
from hybrid_tio.sim.inertial import ImuConfig, imu_sensor
from tests.support.jacobians import assert_factor_jacobians

X, V = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.V


def test_interval_fraction_and_runs_exact():
    st = np.arange(0, 100, 10)
    mask = np.array([1, 1, 1, 0, 1, 1, 1, 1, 0, 0], bool)
    edges = np.array([0, 20, 40, 70, 95])
    np.testing.assert_allclose(interval_fraction(st, mask, edges), [1.0, 2 / 3, 1.0, 1 / 3])  # ends inclusive
    assert runs_of(np.array([True, True, False, True]), np.array([0.0, 1.0, 2.0, 3.0, 4.0])) == [(0.0, 2.0), (3.0, 4.0)]


def test_body_imu_detector_releases_at_motion_start():
    """A long still stretch then a slow turn: no interval after the turn starts is called still."""
    rng = np.random.default_rng(0)
    cfg = ImuConfig()
    n = 200 * 20
    t = np.arange(n) * 5_000_000
    gyro = rng.normal(0, cfg.gyro_noise_density * np.sqrt(200), (n, 3)) + np.array([3e-3, -2e-3, 4e-3])  # biased
    accel = rng.normal(0, cfg.accel_noise_density * np.sqrt(200), (n, 3)) + np.array([0.03, -0.02, 9.80665])
    gyro[3000:, 2] += 0.3  # a 0.3 rad/s turn starts at 15 s after 15 s of standstill
    imu = ImuData(t, gyro, accel)
    sc = StandstillConfig(edge_margin_s=0.0)  # the detector alone (the margin is tested below)
    mask = imu_still_mask(imu, imu_sensor(cfg, 200.0), sc)
    edges = np.arange(0, t[-1], 100_000_000)
    still = still_intervals(edges, imu, mask, sc)
    k_move = int(np.searchsorted(edges, t[3000], side="right")) - 1  # interval holding the first moving sample
    assert still[:k_move - 1].all() and not still[k_move:].any()


def test_wheels_veto_a_constant_velocity_drive_that_looks_still_to_the_imu():
    st = np.arange(0, 2_000_000_000, 20_000_000)
    imu = ImuData(st, np.zeros((len(st), 3)), np.tile([0.0, 0.0, 9.81], (len(st), 1)))
    imu_still = np.ones(len(st), bool)  # straight, constant speed: the IMU sees gravity only
    rng = np.random.default_rng(0)
    sensor = WheelSensor(50.0, speed_noise=0.01, yaw_rate_noise=0.01)
    v = np.where(st < 1_000_000_000, 0.0, 0.05) + rng.normal(0, 0.01, len(st))  # creeping at 5 cm/s
    wheel = WheelData(st, v, rng.normal(0, 0.01, len(st)))
    edges = np.array([0, 500_000_000, 990_000_000, 1_500_000_000])
    sc = StandstillConfig(edge_margin_s=0.0)
    assert still_intervals(edges, imu, imu_still, sc, (wheel, sensor)).tolist() == [True, True, False]
    assert wheel_still_intervals(np.array([1, 10]), wheel, sensor, sc).tolist() == [False]  # no sample inside
    assert still_intervals(edges, imu, imu_still, sc).tolist() == [True, True, True]


def test_still_runs_shrink_by_the_margin_at_both_ends_but_not_at_the_data_ends():
    edges = np.array([0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1000]) * 1_000_000  # ns
    flags = np.array([1, 1, 1, 0, 1, 1, 1, 1, 1, 0], bool)
    assert shrink_runs(flags, edges, 0.1).astype(int).tolist() == [1, 1, 0, 0, 0, 1, 1, 1, 0, 0]
    assert shrink_runs(flags, edges, 0.15).astype(int).tolist() == [1, 0, 0, 0, 0, 0, 1, 0, 0, 0]
    assert shrink_runs(flags, edges, 0.0).tolist() == flags.tolist()
    assert shrink_runs(np.ones(10, bool), edges, 0.3).all()  # a run over the whole data is not shortened


def test_a_ramp_the_detectors_miss_gets_no_standstill_at_its_start():
    """A robot creeping off at 0.2 m/s^2 looks still to the IMU (constant specific force direction) and
    to 3 noisy wheel samples per interval for ~0.2 s; with the margin the last still keyframe is well
    before the ramp (the simulated robot was at 1.4 cm/s at the last standstill keyframe without it)."""
    rng = np.random.default_rng(1)
    st = np.arange(0, 3_000_000_000, 20_000_000)
    t = st / 1e9
    v_true = np.clip(t - 2.0, 0, None) * 0.2
    imu = ImuData(st, np.zeros((len(st), 3)), np.tile([0.0, 0.0, 9.81], (len(st), 1)))
    sensor = WheelSensor(50.0, speed_noise=0.02, yaw_rate_noise=0.02)
    wheel = WheelData(st, v_true + rng.normal(0, 0.02, len(st)), rng.normal(0, 0.02, len(st)))
    edges = np.arange(0, 3_000_000_000, 66_666_667)
    imu_still = np.ones(len(st), bool)
    def worst_speed(margin_s: float) -> float:  # true speed where a zero-velocity prior sits (interval ends)
        still = still_intervals(edges, imu, imu_still, StandstillConfig(edge_margin_s=margin_s), (wheel, sensor))
        return float(np.interp(edges[1:][still] / 1e9, t, v_true).max())

    assert worst_speed(0.0) > 0.02  # 20 sigma of the 1 mm/s prior
    assert worst_speed(0.15) < 1e-6


def test_standstill_factor_errors_exact():
    sc = StandstillConfig(vel_sigma_mps=1e-3, rot_sigma_rad=1e-4, pos_sigma_m=1e-3)
    fv, fx = standstill_factors(X(0), X(1), V(1), sc)
    v = gtsam.Values()
    v.insert(X(0), gtsam.Pose3())
    v.insert(X(1), gtsam.Pose3(gtsam.Rot3(), np.array([0.002, 0.0, 0.0])))
    v.insert(V(1), np.array([0.0, 0.003, 0.0]))
    assert fv.error(v) == pytest.approx(0.5 * 3.0**2)
    assert fx.error(v) == pytest.approx(0.5 * 2.0**2)


def test_standstill_factor_jacobians_match_numerical(rng):
    fv, fx = standstill_factors(X(0), X(1), V(1), StandstillConfig())
    x0 = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3))
    x1 = x0.compose(gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.01), rng.normal(size=3) * 0.01))
    assert_factor_jacobians(fv, {V(1): rng.normal(size=3) * 0.01})
    assert_factor_jacobians(fx, {X(0): x0, X(1): x1})
