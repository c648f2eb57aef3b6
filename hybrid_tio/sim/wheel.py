"""Wheel odometry of a differential-drive base: forward speed and yaw rate with scale errors, noise and slip.

Public API::

    wheel = wheel_from_trajectory(traj, t_s, WheelConfig(), rng)   # WheelSamples: v, omega, slips, truth
    sensor = wheel_sensor(cfg, rate_hz)                             # core.sensors.WheelSensor

Model (base frame = body frame, x forward, z up): ``v = (1 + e_v) v_x (1 + s(t)) + n_v`` and
``omega = (1 + e_w) omega_z + n_w``, with per-sequence scale errors ``e_v, e_w`` (wheel radius and
track width), white noise, and slip events (Poisson in time) during which the wheels over-spin by a
random fraction ``s`` and the yaw rate picks up an extra error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_tio.core.sensors import WheelSensor
from hybrid_tio.sim.motion import SmoothTrajectory


@dataclass
class WheelConfig:
    """Errors of a Turtlebot-like wheel odometry."""

    speed_noise: float = 0.01
    """Forward-speed white noise, m s^-1 per sample."""
    yaw_rate_noise: float = 0.01
    """Yaw-rate white noise, rad s^-1 per sample."""
    speed_scale_sigma: float = 0.01
    """Std of the per-sequence speed scale error (wheel radius), fraction."""
    yaw_rate_scale_sigma: float = 0.02
    """Std of the per-sequence yaw-rate scale error (track width), fraction."""
    slip_rate_hz: float = 1.0 / 30.0
    """Mean number of slip events per second of motion."""
    slip_duration_s: tuple[float, float] = (0.3, 1.5)
    """Range of one slip event's duration, s."""
    slip_fraction: tuple[float, float] = (0.1, 0.5)
    """Range of the wheel over-spin during a slip, fraction of the true speed."""
    slip_yaw_rate: float = 0.05
    """Std of the extra yaw-rate error during a slip, rad s^-1."""


@dataclass
class WheelSamples:
    """Wheel odometry at ``t_s`` (N,) with the true values and the slip intervals used."""

    t_s: np.ndarray
    v: np.ndarray
    """(N,) measured forward speed, m s^-1."""
    omega: np.ndarray
    """(N,) measured yaw rate, rad s^-1."""
    v_true: np.ndarray
    """(N,) true forward speed of the base, m s^-1."""
    omega_true: np.ndarray
    """(N,) true yaw rate, rad s^-1."""
    slips: list[tuple[float, float]]
    """Slip intervals [(t0_s, t1_s)]."""
    speed_scale: float
    """Applied speed scale ``1 + e_v``."""
    yaw_rate_scale: float
    """Applied yaw-rate scale ``1 + e_w``."""


def wheel_from_trajectory(traj: SmoothTrajectory, t_s: np.ndarray, cfg: WheelConfig,
                          rng: np.random.Generator) -> WheelSamples:
    """Wheel odometry of the base moving along ``traj`` (its frame is the base frame) at times ``t_s`` (s)."""
    t_s = np.asarray(t_s, dtype=np.float64)
    k = traj.kinematics(t_s)
    v_true = np.einsum("nj,nj->n", k.R[:, :, 0], k.v)  # velocity along body x
    w_true = k.omega_b[:, 2]
    ev = 1.0 + cfg.speed_scale_sigma * rng.standard_normal()
    ew = 1.0 + cfg.yaw_rate_scale_sigma * rng.standard_normal()
    slip = np.zeros(len(t_s))
    slip_w = np.zeros(len(t_s))
    slips = []
    t = t_s[0] + rng.exponential(1.0 / cfg.slip_rate_hz) if cfg.slip_rate_hz > 0 else np.inf
    while t < t_s[-1]:
        d = rng.uniform(*cfg.slip_duration_s)
        m = (t_s >= t) & (t_s < t + d)
        slip[m] = rng.uniform(*cfg.slip_fraction)
        slip_w[m] = cfg.slip_yaw_rate * rng.standard_normal()
        slips.append((float(t), float(min(t + d, t_s[-1]))))
        t += d + rng.exponential(1.0 / cfg.slip_rate_hz)
    v = ev * v_true * (1.0 + slip) + cfg.speed_noise * rng.standard_normal(len(t_s))
    w = ew * w_true + slip_w * (np.abs(v_true) > 0.01) + cfg.yaw_rate_noise * rng.standard_normal(len(t_s))
    return WheelSamples(t_s, v, w, v_true, w_true, slips, float(ev), float(ew))


def wheel_sensor(cfg: WheelConfig, rate_hz: float) -> WheelSensor:
    """The ``sensors.wheel`` description of wheel odometry simulated with ``cfg``."""
    return WheelSensor(rate_hz=float(rate_hz), speed_noise=cfg.speed_noise, yaw_rate_noise=cfg.yaw_rate_noise)


__all__ = ["WheelConfig", "WheelSamples", "wheel_from_trajectory", "wheel_sensor"]
