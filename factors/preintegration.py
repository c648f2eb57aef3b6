"""IMU preintegration for GTSAM: parameters from an ``ImuSensor`` and gap-aware window integration.

Frames and units: the IMU is the body frame (``T_body_sensor`` = identity for the body IMU), gyro in
rad s^-1, accelerometer specific force in m s^-2, world z-up with gravity ``-GRAVITY`` along z, times
int64 ns. GTSAM's covariances are continuous-time (noise density squared); its defaults are identity,
so every one of them is set here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from hybrid_tio.core.conventions import GRAVITY, NS_PER_S
from hybrid_tio.core.sensors import ImuSensor
from hybrid_tio.core.sequence import ImuData

SIGMA_FLOOR = 1e-6
"""Smallest sigma accepted (SI units); zero or tiny sigmas make GTSAM's systems singular or constrained."""
SIGMA_CEIL = 1e3
"""Largest sigma accepted (SI units)."""


def _cov(sigma: float) -> np.ndarray:
    s = float(np.clip(sigma, SIGMA_FLOOR, SIGMA_CEIL))
    return np.eye(3) * s * s


def make_preintegration_params(imu: ImuSensor, *, integration_sigma: float = 1e-4,
                               noise_scale: float = 1.0) -> gtsam.PreintegrationCombinedParams:
    """Combined-IMU preintegration parameters for a z-up world.

    Args:
        imu: body IMU description (noise densities and bias random walks, continuous time).
        integration_sigma: velocity-to-position integration noise, m s^-1 Hz^-1/2 (GTSAM examples use 1e-4).
        noise_scale: multiplier on the white-noise densities (a tuning knob; 1 = datasheet values).

    Every covariance is set (accelerometer, gyroscope, integration, both bias random walks); sigmas are
    clamped to ``[SIGMA_FLOOR, SIGMA_CEIL]``. ``T_body_sensor`` becomes GTSAM's ``body_P_sensor`` when
    it is not the identity.
    """
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(GRAVITY)
    p.setAccelerometerCovariance(_cov(imu.accel_noise_density * noise_scale))
    p.setGyroscopeCovariance(_cov(imu.gyro_noise_density * noise_scale))
    p.setIntegrationCovariance(_cov(integration_sigma))
    p.setBiasAccCovariance(_cov(imu.accel_random_walk))
    p.setBiasOmegaCovariance(_cov(imu.gyro_random_walk))
    if not np.allclose(imu.T_body_sensor, np.eye(4)):
        p.setBodyPSensor(gtsam.Pose3(imu.T_body_sensor))
    return p


def bias_prior_noise(accel_sigma: float, gyro_sigma: float) -> gtsam.noiseModel.Diagonal:
    """Prior noise on a ``ConstantBias`` [accel (m s^-2), gyro (rad s^-1)] (GTSAM's bias order)."""
    s = np.clip(np.r_[[accel_sigma] * 3, [gyro_sigma] * 3], SIGMA_FLOOR, SIGMA_CEIL)
    return gtsam.noiseModel.Diagonal.Sigmas(s)


class LongImuGap(Exception):
    """The IMU has a gap longer than allowed inside a window; the IMU chain must be cut there."""

    def __init__(self, t_before_ns: int, t_after_ns: int):
        self.t_before_ns = int(t_before_ns)
        self.t_after_ns = int(t_after_ns)
        length_s = (t_after_ns - t_before_ns) / NS_PER_S
        super().__init__(f"IMU gap of {length_s:.3f} s between {t_before_ns} and {t_after_ns} ns")


@dataclass
class WindowReport:
    """What ``integrate_window`` did: samples used and short gaps bridged by interpolation."""

    steps: int
    """Number of ``integrateMeasurement`` calls (all with dt > 0)."""
    bridged: list[tuple[int, int]] = field(default_factory=list)
    """Short gaps (t_before_ns, t_after_ns) that were interpolated with inflated noise."""
    saturated: int = 0
    """Number of clipped samples (at the gyro or accelerometer range) in the window."""


def integrate_window(
    pim: gtsam.PreintegratedCombinedMeasurements,
    imu: ImuData,
    t0_ns: int,
    t1_ns: int,
    *,
    params: gtsam.PreintegrationCombinedParams,
    rate_hz: float,
    gap_factor: float = 2.5,
    max_gap_s: float = 0.5,
    gap_noise_scale: float = 10.0,
    saturation: tuple[float, float] | None = None,
    saturation_noise_scale: float = 1e4,
) -> WindowReport:
    """Integrate the IMU from ``t0_ns`` to ``t1_ns`` exactly into ``pim``.

    The window's ends are interpolated; each step uses the mean of the linearly interpolated samples
    at its ends (trapezoidal), its specific force taken at the mid-step attitude. A step longer than
    ``gap_factor`` nominal periods is a gap: up to ``max_gap_s`` it is bridged by linear interpolation
    at the nominal rate and its white-noise variances are multiplied by ``gap_noise_scale``**2
    (``params`` is the object ``pim`` was built from; it is restored afterwards); a longer gap, or a
    window the IMU does not cover, raises ``LongImuGap`` before anything is integrated.
    ``saturation=(gyro rad s^-1, accel m s^-2)`` marks steps next to a clipped sample: their true rate
    is unknown, so their white-noise sigmas are multiplied by ``saturation_noise_scale``. ``dt <= 0``
    never reaches GTSAM.
    """
    t0_ns, t1_ns = int(t0_ns), int(t1_ns)
    if t1_ns <= t0_ns:
        raise ValueError(f"empty IMU window [{t0_ns}, {t1_ns}] ns")
    period_ns = NS_PER_S / rate_hz
    i0, i1, bridged = _support(imu.stamps_ns, t0_ns, t1_ns, gap_factor * period_ns, max_gap_s * NS_PER_S)
    bounds = _step_bounds(imu.stamps_ns[i0:i1], t0_ns, t1_ns, bridged, period_ns)
    gyro, acc = imu.resample(bounds)
    gm = 0.5 * (gyro[1:] + gyro[:-1])
    am = 0.5 * (acc[1:] + acc[:-1])
    dts = np.diff(bounds) / NS_PER_S
    # GTSAM rotates each step's specific force by the attitude at the step's start; rotating it by half
    # the step's own rotation first makes that the mid-step attitude (second order instead of first)
    am = am + 0.5 * dts[:, None] * np.cross(gm, am)
    mid = 0.5 * (bounds[1:] + bounds[:-1])
    scale = np.ones(len(dts))
    for a, b in bridged:
        scale[(mid > a) & (mid < b)] = gap_noise_scale
    saturated = 0
    if saturation is not None:
        saturated = _mark_saturated(scale, imu, i0, i1, mid, saturation, saturation_noise_scale)
    _integrate_steps(pim, params, am, gm, dts, scale)
    return WindowReport(steps=len(dts), bridged=bridged, saturated=saturated)


def _support(st: np.ndarray, t0_ns: int, t1_ns: int, gap_ns: float,
             max_gap_ns: float) -> tuple[int, int, list[tuple[int, int]]]:
    """Samples strictly inside the window are ``st[i0:i1]``; ``st[i0-1]`` and ``st[i1]`` bracket it. Returns
    (i0, i1, gaps to bridge); raises ``LongImuGap`` where the window is not covered or a gap is too long."""
    i0 = int(np.searchsorted(st, t0_ns, side="right"))  # first sample strictly after t0
    i1 = int(np.searchsorted(st, t1_ns, side="left"))  # first sample at or after t1
    before = int(st[i0 - 1]) if i0 > 0 else None
    after = int(st[i1]) if i1 < len(st) else None
    if before is None or after is None:
        raise LongImuGap(before if before is not None else t0_ns, after if after is not None else t1_ns)
    support = st[i0 - 1 : i1 + 1]
    d = np.diff(support)
    if len(d) and d.max() > max_gap_ns:
        k = int(np.argmax(d))
        raise LongImuGap(int(support[k]), int(support[k + 1]))
    return i0, i1, [(int(support[k]), int(support[k + 1])) for k in np.flatnonzero(d > gap_ns)]


def _step_bounds(inner: np.ndarray, t0_ns: int, t1_ns: int, bridged: list[tuple[int, int]],
                 period_ns: float) -> np.ndarray:
    """Integration step boundaries (ns): the window's ends, the samples inside, and nominal-rate sub-steps
    across bridged gaps."""
    knots = [np.array([t0_ns], dtype=np.int64), inner, np.array([t1_ns], dtype=np.int64)]
    bounds = np.unique(np.concatenate(knots))
    if bridged:
        extra = [np.linspace(a, b, int(np.ceil((b - a) / period_ns)) + 1)[1:-1].astype(np.int64) for a, b in bridged]
        bounds = np.unique(np.concatenate([bounds, *extra]))
        bounds = bounds[(bounds >= t0_ns) & (bounds <= t1_ns)]
    return bounds


def _mark_saturated(scale: np.ndarray, imu: ImuData, i0: int, i1: int, mid: np.ndarray,
                    saturation: tuple[float, float], noise_scale: float) -> int:
    """Raise ``scale`` to ``noise_scale`` on steps next to a clipped sample of ``imu[i0-1 : i1+1]``; returns
    the number of clipped samples."""
    clip = (np.abs(imu.gyro[i0 - 1 : i1 + 1]) >= saturation[0] * (1 - 1e-9)).any(axis=1)
    clip |= (np.abs(imu.accel[i0 - 1 : i1 + 1]) >= saturation[1] * (1 - 1e-9)).any(axis=1)
    if not clip.any():
        return 0
    support = imu.stamps_ns[i0 - 1 : i1 + 1]
    near = np.searchsorted(support, mid)  # steps lie between support[near - 1] and support[near]
    hit = clip[np.clip(near, 0, len(clip) - 1)] | clip[np.clip(near - 1, 0, len(clip) - 1)]
    scale[hit] = np.maximum(scale[hit], noise_scale)
    return int(clip.sum())


def _integrate_steps(pim: gtsam.PreintegratedCombinedMeasurements, params: gtsam.PreintegrationCombinedParams,
                     am: np.ndarray, gm: np.ndarray, dts: np.ndarray, scale: np.ndarray) -> None:
    """``integrateMeasurement`` per step with the white-noise covariances of ``params`` scaled by ``scale**2``
    (restored afterwards)."""
    acc_cov, gyro_cov = params.getAccelerometerCovariance().copy(), params.getGyroscopeCovariance().copy()
    current = 1.0
    try:
        for k in range(len(dts)):
            if scale[k] != current:
                current = float(scale[k])
                params.setAccelerometerCovariance(acc_cov * current**2)
                params.setGyroscopeCovariance(gyro_cov * current**2)
            pim.integrateMeasurement(am[k], gm[k], float(dts[k]))
    finally:
        if current != 1.0:
            params.setAccelerometerCovariance(acc_cov)
            params.setGyroscopeCovariance(gyro_cov)
