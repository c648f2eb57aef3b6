"""IMU preintegration parameters and gap-aware window integration (known answers)."""
from __future__ import annotations

import gtsam
import numpy as np
import pytest

from hybrid_tio.core.conventions import GRAVITY, so3_exp
from hybrid_tio.core.sensors import ImuSensor
from hybrid_tio.core.sequence import ImuData
from hybrid_tio.factors.preintegration import LongImuGap, bias_prior_noise, integrate_window, make_preintegration_params
from tests.support.jacobians import assert_factor_jacobians

X, V, B = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.V, gtsam.symbol_shorthand.B

IMU = ImuSensor(rate_hz=200.0, gyro_noise_density=1.7e-4, gyro_random_walk=2.0e-5, accel_noise_density=2.0e-3,
                accel_random_walk=3.0e-3)


def _stream(duration_s: float, gyro=(0, 0, 0), accel=(0, 0, GRAVITY), rate=200.0, t0_ns=1_000_000_000) -> ImuData:
    n = int(round(duration_s * rate)) + 1
    st = t0_ns + np.round(np.arange(n) * 1e9 / rate).astype(np.int64)
    return ImuData(st, np.tile(np.asarray(gyro, float), (n, 1)), np.tile(np.asarray(accel, float), (n, 1)))


class _Recorder:
    """Stands in for a pim and records every dt that would reach GTSAM."""

    def __init__(self, pim):
        self.pim, self.dts = pim, []

    def integrateMeasurement(self, a, w, dt):
        self.dts.append(dt)
        self.pim.integrateMeasurement(a, w, dt)


def test_params_set_every_covariance_exactly():
    p = make_preintegration_params(IMU, integration_sigma=1e-4)
    np.testing.assert_allclose(p.getAccelerometerCovariance(), np.eye(3) * 2.0e-3**2, rtol=1e-12)
    np.testing.assert_allclose(p.getGyroscopeCovariance(), np.eye(3) * 1.7e-4**2, rtol=1e-12)
    np.testing.assert_allclose(p.getIntegrationCovariance(), np.eye(3) * 1e-8, rtol=1e-12)
    np.testing.assert_allclose(p.getBiasAccCovariance(), np.eye(3) * 3.0e-3**2, rtol=1e-12)
    np.testing.assert_allclose(p.getBiasOmegaCovariance(), np.eye(3) * 2.0e-5**2, rtol=1e-12)
    np.testing.assert_allclose(p.n_gravity, [0, 0, -GRAVITY])


def test_zero_sigma_is_clamped_not_zero():
    p = make_preintegration_params(ImuSensor(200.0, 0.0, 0.0, 0.0, 0.0))
    assert np.all(np.diag(p.getGyroscopeCovariance()) > 0)
    np.testing.assert_allclose(bias_prior_noise(0.0, 0.0).sigmas(), np.full(6, 1e-6))


def test_constant_rate_and_acceleration_known_answer():
    p = make_preintegration_params(IMU)
    w, a = np.array([0.1, -0.2, 0.3]), np.array([0.5, -0.25, 0.1])
    for gyro, accel in [(w, np.zeros(3)), (np.zeros(3), a)]:
        imu = _stream(2.0, gyro=gyro, accel=accel)
        pim = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
        t0 = int(imu.stamps_ns[10]) + 1_234_567  # between samples
        t1 = int(imu.stamps_ns[150]) + 4_000_000
        integrate_window(pim, imu, t0, t1, params=p, rate_hz=200.0)
        T = (t1 - t0) / 1e9
        assert pim.deltaTij() == pytest.approx(T, abs=1e-12)
        np.testing.assert_allclose(pim.deltaRij().matrix(), so3_exp(gyro * T), atol=1e-9)
        np.testing.assert_allclose(pim.deltaVij(), accel * T, atol=1e-9)
        np.testing.assert_allclose(pim.deltaPij(), 0.5 * accel * T**2, atol=1e-9)


def test_dt_never_reaches_gtsam_non_positive():
    p = make_preintegration_params(IMU)
    imu = _stream(1.0)
    st = imu.stamps_ns
    dup = ImuData(np.repeat(st, 2), np.repeat(imu.gyro, 2, axis=0), np.repeat(imu.accel, 2, axis=0))
    for data, t0, t1 in [(imu, st[0], st[50]), (imu, st[3], st[4]), (dup, st[2], st[40]), (imu, st[5] + 1, st[6] - 1)]:
        rec = _Recorder(gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias()))
        integrate_window(rec, data, int(t0), int(t1), params=p, rate_hz=200.0)
        assert min(rec.dts) > 0
        assert sum(rec.dts) == pytest.approx((t1 - t0) / 1e9, abs=1e-12)
    with pytest.raises(ValueError):
        integrate_window(rec, imu, int(st[5]), int(st[5]), params=p, rate_hz=200.0)


def test_short_gap_bridged_with_inflated_noise():
    p = make_preintegration_params(IMU)
    imu = _stream(1.0, accel=(0.3, 0.0, GRAVITY))
    keep = np.ones(len(imu), bool)
    keep[80:100] = False  # 0.1 s gap
    gapped = ImuData(imu.stamps_ns[keep], imu.gyro[keep], imu.accel[keep])
    t0, t1 = int(imu.stamps_ns[0]), int(imu.stamps_ns[-1])
    full = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
    integrate_window(full, imu, t0, t1, params=p, rate_hz=200.0)
    g = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
    rep = integrate_window(g, gapped, t0, t1, params=p, rate_hz=200.0, gap_noise_scale=10.0)
    assert rep.bridged == [(int(imu.stamps_ns[79]), int(imu.stamps_ns[100]))]
    np.testing.assert_allclose(g.deltaVij(), full.deltaVij(), atol=1e-9)
    assert np.all(np.diag(g.preintMeasCov())[3:9] > 1.5 * np.diag(full.preintMeasCov())[3:9])
    np.testing.assert_allclose(p.getAccelerometerCovariance(), np.eye(3) * 2.0e-3**2, rtol=1e-12)  # restored


def test_long_gap_and_uncovered_window_raise_before_integrating():
    p = make_preintegration_params(IMU)
    imu = _stream(2.0)
    keep = np.ones(len(imu), bool)
    keep[100:220] = False  # 0.6 s gap
    gapped = ImuData(imu.stamps_ns[keep], imu.gyro[keep], imu.accel[keep])
    pim = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
    with pytest.raises(LongImuGap) as ei:
        integrate_window(pim, gapped, int(imu.stamps_ns[0]), int(imu.stamps_ns[-1]), params=p, rate_hz=200.0,
                         max_gap_s=0.5)
    assert (ei.value.t_before_ns, ei.value.t_after_ns) == (int(imu.stamps_ns[99]), int(imu.stamps_ns[220]))
    assert pim.deltaTij() == 0.0
    with pytest.raises(LongImuGap):
        t_end = int(imu.stamps_ns[-1])
        integrate_window(pim, imu, t_end - 1000, t_end + 10_000_000, params=p, rate_hz=200.0)


def test_rotating_specific_force_is_second_order_accurate():
    p = make_preintegration_params(IMU)
    w, a = np.array([0.3, -0.5, 1.0]), np.array([2.0, -1.0, 0.5])
    imu = _stream(1.0, gyro=w, accel=a)
    pim = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
    integrate_window(pim, imu, int(imu.stamps_ns[0]), int(imu.stamps_ns[-1]), params=p, rate_hz=200.0)
    ts = np.linspace(0.0, 1.0, 20001)
    Ra = np.array([so3_exp(w * t) @ a for t in ts])
    dv = np.trapezoid(Ra, ts, axis=0)
    # first order (attitude at the step start) would be off by ~0.5 |w x a| dt T ~ 6e-3 m/s
    np.testing.assert_allclose(pim.deltaVij(), dv, atol=2e-5)


def test_clipped_samples_inflate_the_noise_and_are_counted():
    p = make_preintegration_params(IMU)
    imu = _stream(0.5, gyro=(0.0, 0.0, 0.2))
    clipped = ImuData(imu.stamps_ns, imu.gyro.copy(), imu.accel)
    clipped.gyro[40:45, 2] = 34.9
    t0, t1 = int(imu.stamps_ns[0]), int(imu.stamps_ns[-1])
    ref = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
    integrate_window(ref, clipped, t0, t1, params=p, rate_hz=200.0)
    sat = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
    rep = integrate_window(sat, clipped, t0, t1, params=p, rate_hz=200.0, saturation=(34.9, 156.9),
                           saturation_noise_scale=1e3)
    assert rep.saturated == 5
    # six steps touch the five clipped samples: rotation variance grows by about 6 dt (1e3 sigma)^2
    extra = np.diag(sat.preintMeasCov())[2] - np.diag(ref.preintMeasCov())[2]
    assert extra == pytest.approx(6 * 0.005 * (1e3 * 1.7e-4) ** 2, rel=0.05)
    np.testing.assert_allclose(p.getGyroscopeCovariance(), np.eye(3) * 1.7e-4**2, rtol=1e-12)


def test_imu_factor_jacobians_match_numerical_with_bias_and_a_bridged_gap(rng):
    """The CombinedImuFactor built from a gap-bridged window: all six blocks, at a generic biased state."""
    p = make_preintegration_params(IMU)
    imu = _stream(1.0, gyro=(0.3, -0.5, 1.0), accel=(2.0, -1.0, 0.5 + GRAVITY))
    keep = np.ones(len(imu), bool)
    keep[80:100] = False  # 0.1 s gap, bridged with inflated noise
    gapped = ImuData(imu.stamps_ns[keep], imu.gyro[keep], imu.accel[keep])
    pim = gtsam.PreintegratedCombinedMeasurements(p, gtsam.imuBias.ConstantBias())
    integrate_window(pim, gapped, int(imu.stamps_ns[0]), int(imu.stamps_ns[-1]), params=p, rate_hz=200.0)
    f = gtsam.CombinedImuFactor(X(0), V(0), X(1), V(1), B(0), B(1), pim)

    def pose() -> gtsam.Pose3:
        return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.3), rng.normal(size=3))

    def bias() -> gtsam.imuBias.ConstantBias:
        return gtsam.imuBias.ConstantBias(rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.01)

    assert_factor_jacobians(f, {X(0): pose(), V(0): rng.normal(size=3), X(1): pose(), V(1): rng.normal(size=3),
                                B(0): bias(), B(1): bias()})
