"""IMU synthesis from a smooth trajectory (body IMU or foot IMU), consistent with the poses by construction.

Public API::

    ideal = ideal_imu(traj, t_s)                       # (gyro (N,3) rad s^-1, accel (N,3) m s^-2), noise-free
    imu = imu_from_trajectory(traj, t_s, cfg=ImuConfig(), rng=np.random.default_rng(0),
                              initial_bias=None)       # ImuSamples: t_s, gyro, accel, gyro_bias, accel_bias
    sensor = imu_sensor(cfg, rate_hz)                  # hybrid_tio.core.sensors.ImuSensor for sequence.yaml

``traj`` is any ``hybrid_tio.sim.motion.SmoothTrajectory`` (e.g. ``PoseSpline.from_samples``) whose
frame is the IMU frame. The model, in the IMU (body) frame::

    gyro  = omega_b + b_g(t) + n_g,      accel = R_wb^T (a_w - GRAVITY_W) + b_a(t) + n_a

with white noise ``n ~ N(0, density^2 * rate)`` per sample, bias random walks
``b(t_{k+1}) = b(t_k) + N(0, random_walk^2 * dt)`` and clipping at the sensor range. A static,
level IMU measures ``accel = [0, 0, +9.80665]``. ``cfg=None`` gives the noise-free, bias-free IMU.
Defaults are an Xsens MTi-1 (datasheet: gyro 0.007 deg/s/sqrt(Hz), accel 60 ug/sqrt(Hz), in-run
bias stability 10 deg/h and 0.03 mg).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_tio.core.conventions import GRAVITY_W
from hybrid_tio.core.sensors import ImuSensor
from hybrid_tio.sim.motion import SmoothTrajectory


@dataclass
class ImuConfig:
    """Noise, bias and range of a MEMS IMU (continuous-time densities, Kalibr convention)."""

    gyro_noise_density: float = 1.22e-4
    """Gyro white noise, rad s^-1 Hz^-1/2 (MTi-1: 0.007 deg/s/sqrt(Hz))."""
    accel_noise_density: float = 5.9e-4
    """Accelerometer white noise, m s^-2 Hz^-1/2 (MTi-1: 60 ug/sqrt(Hz))."""
    gyro_random_walk: float = 1.0e-5
    """Gyro bias random walk, rad s^-2 Hz^-1/2: the bias wanders by about 7.7e-5 rad s^-1 (16 deg/h)
    in a minute, of the order of the MTi-1's 10 deg/h in-run stability."""
    accel_random_walk: float = 1.0e-4
    """Accelerometer bias random walk, m s^-3 Hz^-1/2 (about 8e-4 m s^-2 per minute)."""
    gyro_bias_sigma: float = 3.5e-3
    """Std of the per-sequence initial gyro bias per axis, rad s^-1 (0.2 deg/s, MTi-1 turn-on bias)."""
    accel_bias_sigma: float = 0.02
    """Std of the per-sequence initial accelerometer bias per axis, m s^-2."""
    saturation_gyro: float = 34.9
    """Gyro range, rad s^-1 (MTi-1: 2000 deg/s)."""
    saturation_accel: float = 156.9
    """Accelerometer range, m s^-2 (MTi-1: 16 g)."""


@dataclass
class ImuSamples:
    """Synthesised IMU samples at true times ``t_s`` (N,), with the biases that were applied."""

    t_s: np.ndarray
    gyro: np.ndarray
    """(N,3) measured angular rate, rad s^-1."""
    accel: np.ndarray
    """(N,3) measured specific force, m s^-2."""
    gyro_bias: np.ndarray
    """(N,3) true gyro bias, rad s^-1."""
    accel_bias: np.ndarray
    """(N,3) true accelerometer bias, m s^-2."""


def ideal_imu(traj: SmoothTrajectory, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free angular rate (rad s^-1) and specific force ``R_wb^T (a_w - g_w)`` (m s^-2) in the IMU frame."""
    k = traj.kinematics(t_s)
    f = np.einsum("nji,nj->ni", k.R, k.a - GRAVITY_W)
    return k.omega_b, f


def _random_walk(rng: np.random.Generator, b0: np.ndarray, sigma: float, t_s: np.ndarray) -> np.ndarray:
    steps = rng.standard_normal((len(t_s) - 1, 3)) * sigma * np.sqrt(np.diff(t_s))[:, None]
    return b0[None, :] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def imu_from_trajectory(traj: SmoothTrajectory, t_s: np.ndarray, cfg: ImuConfig | None = None,
                        rng: np.random.Generator | None = None,
                        initial_bias: tuple[np.ndarray, np.ndarray] | None = None) -> ImuSamples:
    """IMU samples at times ``t_s`` (s, increasing, roughly uniform) on ``traj``.

    ``cfg=None``: ideal IMU (no noise, zero bias, no clipping). Otherwise ``rng`` is required;
    ``initial_bias=(b_g, b_a)`` fixes the biases at ``t_s[0]``, else they are drawn from
    ``cfg.gyro_bias_sigma`` / ``cfg.accel_bias_sigma``. The white-noise std uses the mean rate.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    if len(t_s) < 2 or np.any(np.diff(t_s) <= 0):
        raise ValueError("t_s must be increasing with at least 2 samples")
    gyro, accel = ideal_imu(traj, t_s)
    zeros = np.zeros((len(t_s), 3))
    if cfg is None:
        return ImuSamples(t_s, gyro, accel, zeros, zeros.copy())
    if rng is None:
        raise ValueError("a noisy IMU needs an rng")
    if initial_bias is None:
        bg0 = rng.standard_normal(3) * cfg.gyro_bias_sigma
        ba0 = rng.standard_normal(3) * cfg.accel_bias_sigma
    else:
        bg0, ba0 = (np.asarray(b, dtype=np.float64).reshape(3) for b in initial_bias)
    bg = _random_walk(rng, bg0, cfg.gyro_random_walk, t_s)
    ba = _random_walk(rng, ba0, cfg.accel_random_walk, t_s)
    rate = (len(t_s) - 1) / (t_s[-1] - t_s[0])
    g = gyro + bg + rng.standard_normal(gyro.shape) * cfg.gyro_noise_density * np.sqrt(rate)
    a = accel + ba + rng.standard_normal(accel.shape) * cfg.accel_noise_density * np.sqrt(rate)
    g = np.clip(g, -cfg.saturation_gyro, cfg.saturation_gyro)
    a = np.clip(a, -cfg.saturation_accel, cfg.saturation_accel)
    return ImuSamples(t_s, g, a, bg, ba)


def imu_sensor(cfg: ImuConfig, rate_hz: float, T_body_sensor: np.ndarray | None = None) -> ImuSensor:
    """The ``sensors.imu`` / ``sensors.foot_imu`` description of an IMU simulated with ``cfg``."""
    return ImuSensor(rate_hz=float(rate_hz), gyro_noise_density=cfg.gyro_noise_density,
                     gyro_random_walk=cfg.gyro_random_walk,
                     accel_noise_density=cfg.accel_noise_density, accel_random_walk=cfg.accel_random_walk,
                     T_body_sensor=np.eye(4) if T_body_sensor is None else np.asarray(T_body_sensor, dtype=np.float64),
                     saturation_gyro=cfg.saturation_gyro, saturation_accel=cfg.saturation_accel)


__all__ = ["ImuConfig", "ImuSamples", "ideal_imu", "imu_from_trajectory", "imu_sensor"]
