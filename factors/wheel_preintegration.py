"""Preintegrated wheel odometry: the planar motion of the wheel base between two stamps, with its covariance.

Base frame (``sensors.wheel.T_body_sensor`` is its pose in the body): x forward, z up; the wheels measure the
forward speed ``v`` (m s^-1) and the yaw rate ``w`` (rad s^-1). Between samples ``v`` and ``w`` are linear in time;
each segment between consecutive stamps (and the two end stamps) is integrated as an arc of constant ``v, w`` at
the segment's midpoint values, which is exact for a constant turn::

    theta' = theta + w dt
    p'     = p + v dt sinc(w dt / 2) [cos(theta + w dt / 2), sin(theta + w dt / 2)]

``(theta, p)`` is the base's yaw and position in the base frame at the start. Noise (``WheelNoise``): white speed
and yaw-rate noise (densities), a floor on the position sigma, and a slip term that grows with speed and yaw
rate, constant over the interval (a slip lasts 0.3-1.5 s, longer than a keyframe interval, so it is a bias there,
not white noise). The covariance of ``(theta, px, py)`` is propagated by the step Jacobians ``F`` (state) and ``G``
(``v, w``); the slip term through the sensitivity ``S`` of the end state to a constant ``(v, w)`` offset
(``S' = F S + G``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_tio.core.conventions import ROT, TRANS, make_T, so3_exp


@dataclass(frozen=True)
class WheelNoise:
    """Noise of the wheel odometry for preintegration."""

    speed_density: float
    """White forward-speed noise density, m s^-1 Hz^-1/2 (per-sample sigma / sqrt(rate))."""
    yaw_rate_density: float
    """White yaw-rate noise density, rad s^-1 Hz^-1/2."""
    slip_speed_fraction: float = 0.0
    """Sigma of the speed error held over an interval, as a fraction of the mean |v| (slip, wheel radius)."""
    slip_yaw_rate_fraction: float = 0.0
    """Sigma of the yaw-rate error held over an interval, as a fraction of the mean |w| (track width)."""
    slip_yaw_rate_per_speed: float = 0.0
    """Sigma of the yaw-rate error held over an interval per unit mean |v|, rad s^-1 per m s^-1 (a slipping
    wheel turns the base)."""
    position_floor_m: float = 0.0
    """Sigma added to each horizontal position axis of every interval, m: what a planar kinematic model misses
    (chassis sway, contact-point motion), and what keeps the lateral variance of a still or straight interval
    from vanishing."""


@dataclass(frozen=True)
class WheelDelta:
    """Planar motion of the base from ``t0_ns`` to ``t1_ns``: yaw ``theta`` (rad), position ``p`` (m, start base
    frame), and the covariance of ``(theta, px, py)``."""

    t0_ns: int
    t1_ns: int
    theta: float
    p: np.ndarray
    cov: np.ndarray
    """(3, 3) covariance of ``(theta, px, py)``: rad^2, rad m, m^2."""
    d_offset: np.ndarray
    """(3, 2) sensitivity of ``(theta, px, py)`` to a constant offset on ``(v, w)`` over the interval."""

    def pose(self) -> np.ndarray:
        """4x4 ``T_base0_base1`` (z = 0, roll = pitch = 0)."""
        return make_T(so3_exp(np.array([0.0, 0.0, self.theta])), np.array([self.p[0], self.p[1], 0.0]))

    def pose_covariance(self, sigma_roll_pitch_rad: float, sigma_z_m: float) -> np.ndarray:
        """6x6 covariance of :meth:`pose` in GTSAM order ([rotation, translation], tangent at the pose): the planar
        block from ``cov``, ``sigma_roll_pitch_rad`` on roll and pitch and ``sigma_z_m`` on z (what the wheels do
        not see: loose, or tight as a planar-motion prior)."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        M = np.zeros((6, 3))  # tangent [r, t] from (theta, px, py): r_z = d theta, t = R^T dp
        M[ROT.start + 2, 0] = 1.0
        M[TRANS.start:TRANS.start + 2, 1:] = np.array([[c, s], [-s, c]])
        cov = M @ self.cov @ M.T
        cov[ROT.start, ROT.start] += sigma_roll_pitch_rad**2
        cov[ROT.start + 1, ROT.start + 1] += sigma_roll_pitch_rad**2
        cov[TRANS.start + 2, TRANS.start + 2] += sigma_z_m**2
        return cov


def _sinc(x: float) -> tuple[float, float]:
    """``sin(x) / x`` and its derivative (series below 1e-4)."""
    if abs(x) < 1e-4:
        return 1.0 - x * x / 6.0, -x / 3.0
    return np.sin(x) / x, (x * np.cos(x) - np.sin(x)) / (x * x)


def _segments(t_ns: np.ndarray, v: np.ndarray, w: np.ndarray, t0_ns: int,
              t1_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segment lengths (s) and midpoint ``v, w`` of the piecewise-linear signals on ``[t0_ns, t1_ns]``."""
    inner = t_ns[(t_ns > t0_ns) & (t_ns < t1_ns)]
    knots = np.concatenate([[t0_ns], inner, [t1_ns]]).astype(np.int64)
    mid = (knots[:-1] + knots[1:]) / 2.0
    tf = t_ns.astype(np.float64)
    return np.diff(knots) * 1e-9, np.interp(mid, tf, v), np.interp(mid, tf, w)


def preintegrate(t_ns: np.ndarray, v: np.ndarray, w: np.ndarray, t0_ns: int, t1_ns: int,
                 noise: WheelNoise) -> WheelDelta:
    """The base's motion from ``t0_ns`` to ``t1_ns`` from wheel samples at ``t_ns`` (ns, increasing) that span it."""
    dts, vs, ws = _segments(np.asarray(t_ns), np.asarray(v, float), np.asarray(w, float), int(t0_ns), int(t1_ns))
    theta, p, P, S = integrate_segments(dts, vs, ws, noise)
    return WheelDelta(int(t0_ns), int(t1_ns), theta, p, P, S)


def integrate_segments(dts: np.ndarray, vs: np.ndarray, ws: np.ndarray,
                       noise: WheelNoise) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Arcs of constant ``vs, ws`` (m s^-1, rad s^-1) for ``dts`` (s) each: yaw (rad), position (m), the covariance of
    ``(theta, px, py)`` and the sensitivity (3, 2) to a constant ``(v, w)`` offset (see the module docstring)."""
    theta, p = 0.0, np.zeros(2)
    P, S = np.zeros((3, 3)), np.zeros((3, 2))
    for dt, vk, wk in zip(dts, vs, ws):
        phi = 0.5 * wk * dt
        sinc, dsinc = _sinc(phi)
        h = theta + phi
        u, u_perp = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
        length = vk * dt * sinc
        F = np.eye(3)
        F[1:, 0] = length * u_perp
        G = np.zeros((3, 2))
        G[0, 1] = dt
        G[1:, 0] = dt * sinc * u
        G[1:, 1] = 0.5 * dt * (vk * dt * dsinc * u + length * u_perp)
        Q = np.diag([noise.speed_density**2 / dt, noise.yaw_rate_density**2 / dt])  # white noise over dt
        P = F @ P @ F.T + G @ Q @ G.T
        S = F @ S + G
        theta, p = theta + wk * dt, p + length * u
    span = float(np.sum(dts))
    mean_v = float(np.abs(vs) @ dts) / span
    mean_w = float(np.abs(ws) @ dts) / span
    var_v = (noise.slip_speed_fraction * mean_v) ** 2
    var_w = (noise.slip_yaw_rate_fraction * mean_w) ** 2 + (noise.slip_yaw_rate_per_speed * mean_v) ** 2
    P = P + S @ np.diag([var_v, var_w]) @ S.T + np.diag([0.0, 1.0, 1.0]) * noise.position_floor_m**2
    return float(theta), p, P, S
