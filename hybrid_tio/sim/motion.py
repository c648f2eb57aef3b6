"""Smooth 6-DoF trajectories for the simulator: a B-spline pose curve and the walker/robot generators.

Public API (times in s, world frame z-up, body frame = body IMU, x forward / y left / z up)::

    traj = PoseSpline.from_samples(t_s, positions, rpy)          # uniform t_s, (N,3) m, (N,3) rad
    traj = PoseSpline.from_waypoints(xy, speed_mps=1.0, height_m=1.4)   # constant speed along a polyline
    traj = walk_straight(duration_s=20.0, speed_mps=1.2)         # straight line, standing start and end
    k = traj.kinematics(t_s)     # Kinematics: p, v, a (world), R (R_world_body), omega_b, alpha_b (body)
    T = traj.poses(t_s)          # (N,4,4) T_world_body
    walk = generate_walker(route_xy, duration_s, WalkerConfig(), rng)   # Motion(body, ground)
    drive = generate_robot(route_xy, duration_s, RobotConfig(), rng)

Every trajectory is a ``SmoothTrajectory``: position and Euler angles [roll, pitch, yaw]
(``R = Rz(yaw) Ry(pitch) Rx(roll)``, see ``conventions.R_from_euler``) with analytic first and second
derivatives, so that the IMU synthesised from it (``hybrid_tio.sim.inertial``) is exactly consistent
with the poses. Pitch stays far from +-90 deg for every generator here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import BSpline
from scipy.ndimage import gaussian_filter1d

from hybrid_tio.core.conventions import R_from_euler

SPLINE_DEGREE = 5
"""Degree of the pose B-spline: C4, so angular acceleration and jerk are continuous."""


@dataclass
class Kinematics:
    """Motion of a frame at times ``t_s`` (N,). World quantities are in the z-up world frame."""

    t_s: np.ndarray
    p: np.ndarray
    """(N,3) position in world, m."""
    v: np.ndarray
    """(N,3) velocity in world, m s^-1."""
    a: np.ndarray
    """(N,3) acceleration in world (no gravity), m s^-2."""
    R: np.ndarray
    """(N,3,3) ``R_world_body``."""
    omega_b: np.ndarray
    """(N,3) angular velocity in the body frame, rad s^-1."""
    alpha_b: np.ndarray
    """(N,3) angular acceleration in the body frame, rad s^-2."""

    def poses(self) -> np.ndarray:
        """(N,4,4) ``T_world_body``."""
        T = np.zeros((len(self.t_s), 4, 4))
        T[:, :3, :3] = self.R
        T[:, :3, 3] = self.p
        T[:, 3, 3] = 1.0
        return T


def rotations_from_euler(rpy: np.ndarray) -> np.ndarray:
    """(N,3) [roll, pitch, yaw] -> (N,3,3) rotations (vectorised ``conventions.R_from_euler``)."""
    return np.moveaxis(np.asarray(R_from_euler(np.asarray(rpy, dtype=np.float64).T)), -1, 0).reshape(-1, 3, 3)


def body_rates_from_euler(rpy: np.ndarray, drpy: np.ndarray, ddrpy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Euler angles and their rates (N,3 each) -> body angular velocity and acceleration (N,3 each).

    For ``R = Rz(y) Ry(p) Rx(r)``: ``omega_b = [r' - y' sp, p' cr + y' sr cp, -p' sr + y' cr cp]``
    (the inverse of ``conventions.euler_rate_jacobian``); ``alpha_b`` is its time derivative.
    """
    r, p = rpy[:, 0], rpy[:, 1]
    dr, dp, dy = drpy.T
    ddr, ddp, ddy = ddrpy.T
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    omega = np.stack([dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp], axis=1)
    alpha = np.stack(
        [
            ddr - ddy * sp - dy * cp * dp,
            ddp * cr - dp * sr * dr + ddy * sr * cp + dy * (cr * dr * cp - sr * sp * dp),
            -ddp * sr - dp * cr * dr + ddy * cr * cp - dy * (sr * dr * cp + cr * sp * dp),
        ],
        axis=1,
    )
    return omega, alpha


class SmoothTrajectory:
    """A twice-differentiable pose curve on ``[t_start, t_end]`` (s). Subclasses give ``_euler_state``."""

    t_start: float
    t_end: float

    def _euler_state(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """(p, v, a, rpy, drpy, ddrpy), each (N,3), at times ``t`` (N,) inside the domain."""
        raise NotImplementedError

    def _check(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        if t.size and (t.min() < self.t_start - 1e-9 or t.max() > self.t_end + 1e-9):
            raise ValueError(f"times [{t.min():.3f}, {t.max():.3f}] s outside the trajectory "
                             f"[{self.t_start:.3f}, {self.t_end:.3f}] s")
        return t

    def kinematics(self, t_s) -> Kinematics:
        """Full motion at times ``t_s`` (s); raises ``ValueError`` outside ``[t_start, t_end]``."""
        t = self._check(t_s)
        p, v, a, rpy, drpy, ddrpy = self._euler_state(t)
        omega, alpha = body_rates_from_euler(rpy, drpy, ddrpy)
        return Kinematics(t, p, v, a, rotations_from_euler(rpy), omega, alpha)

    def poses(self, t_s) -> np.ndarray:
        """(N,4,4) ``T_world_body`` at times ``t_s`` (s)."""
        t = self._check(t_s)
        p, _, _, rpy, _, _ = self._euler_state(t)
        T = np.zeros((len(t), 4, 4))
        T[:, :3, :3] = rotations_from_euler(rpy)
        T[:, :3, 3] = p
        T[:, 3, 3] = 1.0
        return T

    def pose(self, t: float) -> np.ndarray:
        """4x4 ``T_world_body`` at one time (s)."""
        return self.poses([t])[0]

    def euler(self, t_s) -> np.ndarray:
        """(N,3) [roll, pitch, yaw] (rad, yaw unwrapped) at times ``t_s``."""
        return self._euler_state(self._check(t_s))[3]


class PoseSpline(SmoothTrajectory):
    """Quintic uniform B-spline over position and Euler angles.

    The control points are the given samples, so the curve is their local smoothing (each point
    depends on the 6 nearest samples): it passes *near* the samples, and a run of >= 6 equal
    samples gives an exactly stationary segment (standing pauses are truly still).
    """

    def __init__(self, t0_s: float, dt_s: float, positions: np.ndarray, rpy: np.ndarray):
        positions = np.asarray(positions, dtype=np.float64)
        rpy = np.asarray(rpy, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 3 or rpy.shape != positions.shape:
            raise ValueError("positions and rpy must both be (N, 3)")
        if len(positions) < 2 or dt_s <= 0:
            raise ValueError("need at least 2 samples and dt_s > 0")
        k = SPLINE_DEGREE
        pad = (k - 1) // 2  # hold the end samples so that the domain is exactly [t0, t0 + (N-1) dt]
        ctrl = np.concatenate([np.repeat(positions[:1], pad, 0), positions, np.repeat(positions[-1:], pad, 0)])
        ang = np.concatenate([np.repeat(rpy[:1], pad, 0), rpy, np.repeat(rpy[-1:], pad, 0)])
        n = len(ctrl)
        knots = t0_s + (np.arange(n + k + 1) - (k + 1) / 2 - pad) * dt_s
        self.t_start = float(t0_s)
        self.t_end = float(t0_s + (len(positions) - 1) * dt_s)
        self._pos = BSpline(knots, ctrl, k, extrapolate=False)
        self._ang = BSpline(knots, ang, k, extrapolate=False)
        self._dpos, self._ddpos = self._pos.derivative(1), self._pos.derivative(2)
        self._dang, self._ddang = self._ang.derivative(1), self._ang.derivative(2)

    @classmethod
    def from_samples(cls, t_s: np.ndarray, positions: np.ndarray, rpy: np.ndarray) -> PoseSpline:
        """Spline through uniformly spaced samples (t in s, positions m, [roll, pitch, yaw] rad).

        Yaw is unwrapped here, so it may be given in (-pi, pi].
        """
        t_s = np.asarray(t_s, dtype=np.float64)
        dt = np.diff(t_s)
        if len(t_s) < 2 or np.any(dt <= 0) or np.ptp(dt) > 1e-6 * dt.mean():
            raise ValueError("t_s must be uniformly spaced and increasing")
        rpy = np.array(rpy, dtype=np.float64)
        rpy[:, 2] = np.unwrap(rpy[:, 2])
        return cls(float(t_s[0]), float(dt.mean()), positions, rpy)

    @classmethod
    def from_waypoints(cls, waypoints: np.ndarray, *, speed_mps: float = 1.0, height_m: float = 1.4,
                       corner_radius_m: float = 0.5, hold_s: float = 1.0, dt_s: float = 0.05,
                       t0_s: float = 0.0) -> PoseSpline:
        """Constant-speed level motion along a polyline (M,2) or (M,3) (m), yaw along the path.

        The corners are rounded over ``corner_radius_m``; the body stands still ``hold_s`` at both
        ends (speed ramps up and down over about 1 s). With (M,2) waypoints z is ``height_m``.
        """
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] not in (2, 3) or len(wp) < 2:
            raise ValueError("waypoints must be (M, 2) or (M, 3) with M >= 2")
        if speed_mps <= 0:
            raise ValueError("speed_mps must be positive")
        path = SmoothPath(wp[:, :2], corner_radius_m)
        z_path = np.full(len(wp), height_m) if wp.shape[1] == 2 else wp[:, 2]
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wp[:, :2], axis=0), axis=1))])
        t_move = path.length / speed_mps + 1.0  # 1 s linear ramps at both ends of the move
        t = np.arange(0.0, 2 * hold_s + t_move + dt_s / 2, dt_s)
        v = speed_mps * np.clip(np.minimum(t - hold_s, hold_s + t_move - t), 0.0, 1.0)
        s = np.minimum(np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt_s)]), path.length)
        xy, yaw = path.at(s)
        z = np.interp(s * cum[-1] / max(path.length, 1e-9), cum, z_path)
        rpy = np.column_stack([np.zeros_like(s), np.zeros_like(s), yaw])
        return cls.from_samples(t0_s + t, np.column_stack([xy, z]), rpy)

    def _euler_state(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        t = np.clip(t, self.t_start, self.t_end)
        return self._pos(t), self._dpos(t), self._ddpos(t), self._ang(t), self._dang(t), self._ddang(t)


class SmoothPath:
    """A polyline (M,2) in m, rounded at its corners and parametrised by arc length."""

    def __init__(self, waypoints_xy: np.ndarray, corner_radius_m: float, ds_m: float = 0.02):
        wp = np.asarray(waypoints_xy, dtype=np.float64)
        seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])
        wp = wp[keep]
        if len(wp) < 2:
            raise ValueError("path needs two distinct waypoints")
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(wp, axis=0), axis=1))])
        u = np.arange(0.0, cum[-1] + ds_m, ds_m)
        dense = np.column_stack([np.interp(u, cum, wp[:, 0]), np.interp(u, cum, wp[:, 1])])
        sigma = max(corner_radius_m / ds_m, 1e-3)
        # Odd (point) reflection at both ends keeps the end points fixed and straight lines straight.
        n = min(int(4 * sigma) + 1, len(dense) - 1)
        ext = np.concatenate([2 * dense[0] - dense[n:0:-1], dense, 2 * dense[-1] - dense[-2:-n - 2:-1]])
        smooth = gaussian_filter1d(ext, sigma, axis=0, mode="nearest")[n:n + len(dense)]
        d = np.linalg.norm(np.diff(smooth, axis=0), axis=1)
        # Drop repeated points (a U-turn's apex) so that arc length strictly increases and the
        # heading is continuous in s.
        keep = np.concatenate([[True], d > 1e-9])
        smooth, d = smooth[keep], d[keep[1:]]
        self._s = np.concatenate([[0.0], np.cumsum(d)])
        self._xy = smooth
        tangent = np.gradient(smooth, axis=0)
        self._yaw = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
        self.length = float(self._s[-1])
        dyaw = np.gradient(self._yaw) / np.maximum(np.gradient(self._s), 1e-9)
        self._curv = np.abs(gaussian_filter1d(dyaw, 2.0))

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N,2) m and heading (N,) rad (unwrapped) at arc lengths ``s`` (m, clamped)."""
        s = np.clip(s, 0.0, self.length)
        xy = np.column_stack([np.interp(s, self._s, self._xy[:, 0]), np.interp(s, self._s, self._xy[:, 1])])
        return xy, np.interp(s, self._s, self._yaw)

    def curvature(self, s: np.ndarray) -> np.ndarray:
        """Absolute curvature (1/m) at arc lengths ``s``."""
        return np.interp(np.clip(s, 0.0, self.length), self._s, self._curv)

    def samples_between(self, s0: float, s1: float) -> tuple[np.ndarray, np.ndarray]:
        """Arc lengths (m) and curvatures (1/m) of the path's own samples in [s0, s1]."""
        i0, i1 = np.searchsorted(self._s, [s0, s1])
        return self._s[i0:i1 + 1], self._curv[i0:i1 + 1]


def walk_straight(duration_s: float, speed_mps: float = 1.2, *, height_m: float = 1.4, hold_s: float = 1.0,
                  heading_rad: float = 0.0) -> PoseSpline:
    """Level straight-line motion at ``speed_mps`` from the origin along ``heading_rad``, standing ``hold_s``
    at both ends, lasting ``duration_s`` (at least ``2 hold_s + 1 s`` plus 0.1 m of travel)."""
    L = max(speed_mps * (duration_s - 2 * hold_s - 1.0), 0.1)
    d = np.array([np.cos(heading_rad), np.sin(heading_rad)])
    return PoseSpline.from_waypoints(np.array([[0.0, 0.0], d * L]), speed_mps=speed_mps, height_m=height_m,
                                     hold_s=hold_s)


# ------------------------------------------------------------------------------------ generators
@dataclass
class WalkerConfig:
    """Hand-held walker: a person carrying the camera/IMU rig."""

    cruise_speed_mps: tuple[float, float] = (0.8, 1.3)
    """Range of the walking speeds drawn per leg, m s^-1 (issue: about 0.5-1.5)."""
    slow_speed_mps: float = 0.5
    """Speed of occasional slow legs, m s^-1."""
    slow_probability: float = 0.15
    """Probability that a leg is slow."""
    leg_duration_s: tuple[float, float] = (4.0, 10.0)
    """Duration of one constant-target-speed leg, s."""
    pause_probability: float = 0.25
    """Probability that a leg is followed by a standing pause."""
    pause_duration_s: tuple[float, float] = (1.5, 4.0)
    """Standing-pause duration, s."""
    start_hold_s: float = 2.0
    """Standing still at the start (for estimator initialisation), s; ``simulate`` counts it from the first
    camera frame."""
    max_accel_mps2: float = 0.8
    """Walking acceleration limit, m s^-2."""
    max_lateral_accel_mps2: float = 1.0
    """Speed is lowered in turns so that v^2 * curvature stays below this, m s^-2."""
    max_yaw_rate_rps: float = 2.0
    """... and so that the path's turn rate v * curvature stays below this, rad s^-1."""
    corner_radius_m: float = 0.6
    """Rounding of the route's corners, m."""
    height_m: float = 1.4
    """Rig height above the floor, m."""
    bob_amplitude_m: float = 0.025
    """Vertical gait bobbing (at step frequency) at 1 m s^-1, m."""
    sway_amplitude_m: float = 0.02
    """Lateral sway (at stride frequency) at 1 m s^-1, m."""
    gait_roll_deg: float = 1.5
    """Roll oscillation at stride frequency at 1 m s^-1, deg."""
    gait_yaw_deg: float = 2.0
    """Yaw oscillation at stride frequency at 1 m s^-1, deg."""
    head_yaw_deg: float = 12.0
    """Std of the slow look-around yaw of the rig (head/arm motion), deg."""
    head_pitch_deg: float = 4.0
    """Std of the slow pitch wander, deg."""
    head_roll_deg: float = 2.0
    """Std of the slow roll wander, deg."""
    head_bandwidth_hz: float = 0.3
    """Bandwidth of the head/arm wander, Hz."""
    tilt_deg: float = 3.0
    """Std of the per-sequence constant roll/pitch of the held rig, deg."""
    spline_dt_s: float = 0.05
    """Knot spacing of the pose spline, s."""


@dataclass
class RobotConfig:
    """Turtlebot-like planar differential-drive robot."""

    speed_mps: tuple[float, float] = (0.2, 0.7)
    """Range of the cruise speeds drawn per leg, m s^-1 (issue: 0.2-0.7)."""
    leg_duration_s: tuple[float, float] = (5.0, 12.0)
    """Duration of one constant-target-speed leg, s."""
    pause_probability: float = 0.2
    """Probability that a leg is followed by a stop."""
    pause_duration_s: tuple[float, float] = (1.5, 4.0)
    """Stop duration, s."""
    start_hold_s: float = 2.0
    """Standing still at the start, s; ``simulate`` counts it from the first camera frame."""
    max_accel_mps2: float = 0.5
    """Linear acceleration limit, m s^-2."""
    max_yaw_rate_rps: float = 1.0
    """Yaw-rate limit: speed drops in turns so that v * curvature stays below it, rad s^-1."""
    corner_radius_m: float = 0.4
    """Rounding of the route's corners, m."""
    height_m: float = 0.3
    """Height of the sensor rig (body frame) above the floor, m."""
    spline_dt_s: float = 0.05
    """Knot spacing of the pose spline, s."""
    vibration_accel_mps2: float = 0.2
    """RMS vertical acceleration of the chassis vibration at ``vibration_speed_mps`` and above, m s^-2
    (horizontal: half of it); see ``Vibration``."""
    vibration_rate_rps: float = 0.02
    """RMS roll and pitch rate of the chassis vibration at full amplitude, rad s^-1 (yaw: a third of it)."""
    vibration_band_hz: tuple[float, float] = (12.0, 35.0)
    """Band of the vibration's frequencies (three random tones per axis), Hz."""
    vibration_speed_mps: float = 0.2
    """Driving speed from which the vibration has full amplitude (it grows linearly from 0 at rest), m s^-1."""


class Vibration:
    """Small high-frequency chassis vibration of a wheeled robot, as additive position and Euler-angle terms.

    A Turtlebot-class base on a hard indoor floor rides on a caster and two wheels that pass over tile joints,
    grout and grit; with its motors running, that excites the chassis and the sensor mast at tens of Hz. Each
    axis is a sum of three tones with random frequencies in ``vibration_band_hz`` and random phases, scaled to an
    RMS acceleration of ``vibration_accel_mps2`` vertically (half horizontally) and an RMS rate of
    ``vibration_rate_rps`` in roll and pitch (a third in yaw): a few tenths of m s^-2 and a few hundredths of
    rad s^-1 while driving, 10-25 times the accelerometer's and gyro's white noise per sample at 200 Hz (about
    8e-3 m s^-2 and 1.7e-3 rad s^-1), as in the IMU logs of small indoor robots. The displacement is
    micrometres. The amplitude follows the speed envelope (0 at rest, 1 from ``vibration_speed_mps``), a quintic
    B-spline with the pose spline's knots, so standing pauses stay exactly still. Figure:
    ``python benchmarks/sim_fidelity.py`` writes ``runs/sim_fidelity/robot_vibration.png``.
    """

    def __init__(self, t: np.ndarray, speed: np.ndarray, cfg: RobotConfig, rng: np.random.Generator) -> None:
        m = np.clip(speed / cfg.vibration_speed_mps, 0.0, 1.0)
        m[speed < 1e-6] = 0.0
        zeros = np.zeros(len(t))
        self._envelope = PoseSpline.from_samples(t, np.column_stack([m, zeros, zeros]), np.zeros((len(t), 3)))
        lo, hi = cfg.vibration_band_hz
        self._omega = 2 * np.pi * rng.uniform(lo, hi, (6, 3))  # (axis: x y z roll pitch yaw, tone)
        self._phase = rng.uniform(0.0, 2 * np.pi, (6, 3))
        rms = np.array([0.5, 0.5, 1.0]) * cfg.vibration_accel_mps2
        rate = np.array([1.0, 1.0, 1.0 / 3.0]) * cfg.vibration_rate_rps
        # a tone c sin(w t) has RMS acceleration c w^2 / sqrt(2) and rate c w / sqrt(2): three tones share the RMS
        self._amp = np.vstack([rms[:, None] * np.sqrt(2 / 3) / self._omega[:3] ** 2,
                               rate[:, None] * np.sqrt(2 / 3) / self._omega[3:]])

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """(dp, dv, da, drpy, ddrpy, dddrpy) at times ``t`` (N,): each (N, 3), m / rad and their derivatives."""
        e, de, dde = (x[:, 0] for x in self._envelope._euler_state(t)[:3])
        arg = t[:, None, None] * self._omega + self._phase  # (N, 6, 3)
        sn, cs = np.sin(arg), np.cos(arg)
        x = (self._amp * sn).sum(-1)
        dx = (self._amp * self._omega * cs).sum(-1)
        ddx = -(self._amp * self._omega**2 * sn).sum(-1)
        e, de, dde = e[:, None], de[:, None], dde[:, None]
        y, dy, ddy = e * x, de * x + e * dx, dde * x + 2 * de * dx + e * ddx
        return y[:, :3], dy[:, :3], ddy[:, :3], y[:, 3:], dy[:, 3:], ddy[:, 3:]


class Perturbed(SmoothTrajectory):
    """``base`` plus small additive terms on position and Euler angles, each a callable giving the terms and their
    first two time derivatives (like ``Vibration``), so the IMU synthesised from it stays exactly consistent with its
    poses."""

    def __init__(self, base: SmoothTrajectory, *terms) -> None:
        self.base, self.terms = base, terms
        self.t_start, self.t_end = base.t_start, base.t_end

    def _euler_state(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        state = tuple(np.array(x, dtype=np.float64) for x in self.base._euler_state(t))
        for term in self.terms:
            for x, dx in zip(state, term(t)):
                x += dx
        return state


@dataclass
class Motion:
    """A generated platform motion: the rig (``body``) and its floor track (``ground``, z = 0, yaw only)."""

    body: SmoothTrajectory
    ground: PoseSpline
    route_length_m: float


def _speed_schedule(duration_s: float, hold_s: float, leg_s: tuple[float, float], speeds, pause_p: float,
                    pause_s: tuple[float, float], rng: np.random.Generator) -> list[tuple[float, float]]:
    """[(t_end_s, target speed m s^-1)] legs covering ``duration_s``; ``speeds()`` draws one speed."""
    legs = [(hold_s, 0.0)]
    t = hold_s
    while t < duration_s:
        t += rng.uniform(*leg_s)
        legs.append((t, speeds()))
        if rng.random() < pause_p:
            t += rng.uniform(*pause_s)
            legs.append((t, 0.0))
    return legs


def _follow(path: SmoothPath, legs: list[tuple[float, float]], t: np.ndarray, max_accel: float, curvature_limit,
            max_yaw_rate: float) -> np.ndarray:
    """Arc length s(t) (m) for a rate-limited speed tracking the leg targets and the curvature limit.

    The heading may never turn faster than ``max_yaw_rate`` (rad s^-1): where the path turns more
    sharply than the planner's curvature estimate resolves (a U-turn's cusp), the step is shortened
    so the walker turns on the spot at that rate instead of spinning.
    """
    ends = np.array([e for e, _ in legs])
    targets = np.array([v for _, v in legs])
    dt = t[1] - t[0]
    s = np.zeros(len(t))
    v = 0.0
    for i in range(1, len(t)):
        target = targets[min(np.searchsorted(ends, t[i - 1], side="right"), len(targets) - 1)]
        # Brake in time for every curvature limit within the braking distance (every path sample:
        # a U-turn's narrow curvature spike cannot hide between look-ahead points).
        s_ahead, k_ahead = path.samples_between(s[i - 1], s[i - 1] + v * v / (2 * max_accel) + 0.2)
        if len(s_ahead):
            reach = np.sqrt(curvature_limit(k_ahead) ** 2 + 2 * max_accel * (s_ahead - s[i - 1]))
            target = min(target, float(np.min(reach)))
        remaining = path.length - s[i - 1]
        target = min(target, np.sqrt(max(2 * max_accel * 0.8 * remaining, 0.0)))
        v = float(np.clip(target, v - max_accel * dt, v + max_accel * dt))
        s_next = min(s[i - 1] + v * dt, path.length)
        s_next = _limit_turn(path, s[i - 1], s_next, max_yaw_rate * dt)
        v = min(v, (s_next - s[i - 1]) / dt)
        s[i] = s_next
    return s


def _limit_turn(path: SmoothPath, s0: float, s1: float, max_dyaw: float) -> float:
    """Largest s in [s0, s1] whose heading differs from that at s0 by at most ``max_dyaw`` (rad)."""
    yaw0 = path.at(np.array([s0]))[1][0]
    if abs(path.at(np.array([s1]))[1][0] - yaw0) <= max_dyaw:
        return s1
    lo, hi = s0, s1
    for _ in range(30):  # bisection: heading is piecewise linear (monotone between samples) in s
        mid = 0.5 * (lo + hi)
        if abs(path.at(np.array([mid]))[1][0] - yaw0) <= max_dyaw:
            lo = mid
        else:
            hi = mid
    return lo if lo > s0 else s1  # no progress possible: a true heading step, taken at once


def _knot_times(duration_s: float, dt: float) -> np.ndarray:
    """Knot times 0, dt, ... up to the first multiple of ``dt`` >= ``duration_s`` (the domain covers it)."""
    return np.arange(int(np.ceil(duration_s / dt - 1e-9)) + 1) * dt


def _smooth_noise(rng: np.random.Generator, n: int, dt: float, bandwidth_hz: float) -> np.ndarray:
    """Unit-std low-pass Gaussian noise of length ``n`` sampled every ``dt`` s."""
    sigma = 1.0 / (2 * np.pi * bandwidth_hz * dt)
    x = gaussian_filter1d(rng.standard_normal(n + int(8 * sigma)), sigma)[int(4 * sigma): int(4 * sigma) + n]
    return x / max(float(np.std(x)), 1e-12)


def _ground_spline(t: np.ndarray, xy: np.ndarray, yaw: np.ndarray) -> PoseSpline:
    zeros = np.zeros(len(t))
    return PoseSpline.from_samples(t, np.column_stack([xy, zeros]), np.column_stack([zeros, zeros, yaw]))


def generate_walker(route_xy: np.ndarray, duration_s: float, cfg: WalkerConfig, rng: np.random.Generator,
                    t0_s: float = 0.0) -> Motion:
    """A walk of ``duration_s`` seconds along ``route_xy`` (M,2) m, starting at ``t0_s``.

    Legs of random speed, standing pauses, slowing in turns; gait bobbing and sway scale with speed;
    slow head/arm wander of the rig that fades out while standing (pauses are exactly still).
    """
    dt = cfg.spline_dt_s
    t = _knot_times(duration_s, dt)
    path = SmoothPath(route_xy, cfg.corner_radius_m)
    lo, hi = cfg.cruise_speed_mps
    legs = _speed_schedule(duration_s, cfg.start_hold_s, cfg.leg_duration_s,
                           lambda: cfg.slow_speed_mps if rng.random() < cfg.slow_probability else rng.uniform(lo, hi),
                           cfg.pause_probability, cfg.pause_duration_s, rng)
    s = _follow(path, legs, t, cfg.max_accel_mps2,
                lambda k: np.minimum(np.sqrt(cfg.max_lateral_accel_mps2 / np.maximum(k, 1e-6)),
                                     cfg.max_yaw_rate_rps / np.maximum(k, 1e-6)),
                cfg.max_yaw_rate_rps)
    xy, yaw = path.at(s)
    speed = np.gradient(s, dt)
    # Motion factor: 0 when standing, 1 from 0.3 m/s; rounded so that pauses stay exactly still.
    m = np.clip(speed / 0.3, 0.0, 1.0)
    m[speed < 1e-6] = 0.0
    step_hz = 1.0 + 0.65 * speed
    phase = 2 * np.pi * np.cumsum(step_hz) * dt  # step phase; the stride phase is half of it
    amp = np.minimum(speed, 1.5)
    left = np.column_stack([-np.sin(yaw), np.cos(yaw)])
    xy_body = xy + left * (cfg.sway_amplitude_m * amp * np.sin(phase / 2))[:, None]
    z = cfg.height_m + cfg.bob_amplitude_m * amp * np.cos(phase)
    tilt = np.deg2rad(cfg.tilt_deg) * rng.standard_normal(2)
    head = np.column_stack([_smooth_noise(rng, len(t), dt, cfg.head_bandwidth_hz) for _ in range(3)])
    head *= np.deg2rad([cfg.head_roll_deg, cfg.head_pitch_deg, cfg.head_yaw_deg]) * m[:, None]
    roll = tilt[0] + head[:, 0] + np.deg2rad(cfg.gait_roll_deg) * amp * np.sin(phase / 2)
    pitch = tilt[1] + head[:, 1]
    yaw_body = yaw + head[:, 2] + np.deg2rad(cfg.gait_yaw_deg) * amp * np.sin(phase / 2 + 0.5)
    tt = t0_s + t
    body = PoseSpline.from_samples(tt, np.column_stack([xy_body, z]), np.column_stack([roll, pitch, yaw_body]))
    return Motion(body, _ground_spline(tt, xy, yaw), path.length)


def generate_robot(route_xy: np.ndarray, duration_s: float, cfg: RobotConfig, rng: np.random.Generator,
                   t0_s: float = 0.0) -> Motion:
    """A planar drive of ``duration_s`` seconds along ``route_xy`` (M,2) m: z and roll/pitch constant but for the
    chassis ``Vibration`` while driving (the floor track ``ground`` has none: it is what the wheels measure)."""
    dt = cfg.spline_dt_s
    t = _knot_times(duration_s, dt)
    path = SmoothPath(route_xy, cfg.corner_radius_m)
    legs = _speed_schedule(duration_s, cfg.start_hold_s, cfg.leg_duration_s, lambda: rng.uniform(*cfg.speed_mps),
                           cfg.pause_probability, cfg.pause_duration_s, rng)
    s = _follow(path, legs, t, cfg.max_accel_mps2, lambda k: cfg.max_yaw_rate_rps / np.maximum(k, 1e-6),
                cfg.max_yaw_rate_rps)
    xy, yaw = path.at(s)
    tt = t0_s + t
    zeros = np.zeros(len(t))
    body = PoseSpline.from_samples(tt, np.column_stack([xy, np.full(len(t), cfg.height_m)]),
                                   np.column_stack([zeros, zeros, yaw]))
    vibration = Vibration(tt, np.gradient(s, dt), cfg, rng)  # drawn last: the drive does not depend on it
    return Motion(Perturbed(body, vibration), _ground_spline(tt, xy, yaw), path.length)


def stationary_intervals(traj: SmoothTrajectory, *, rate_hz: float = 200.0, max_speed_mps: float = 1e-3,
                         max_rate_rps: float = 1e-3, min_duration_s: float = 0.5) -> list[tuple[float, float]]:
    """Intervals [(t0_s, t1_s)] of at least ``min_duration_s`` where the frame is (numerically) at rest."""
    t = np.arange(traj.t_start, traj.t_end, 1.0 / rate_hz)
    k = traj.kinematics(t)
    still = (np.linalg.norm(k.v, axis=1) < max_speed_mps) & (np.linalg.norm(k.omega_b, axis=1) < max_rate_rps)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(np.int8), [0]])))
    out = []
    for a, b in zip(edges[::2], edges[1::2]):
        if t[b - 1] - t[a] >= min_duration_s:
            out.append((float(t[a]), float(t[b - 1])))
    return out


__all__ = [
    "Kinematics",
    "Motion",
    "Perturbed",
    "PoseSpline",
    "RobotConfig",
    "SmoothPath",
    "SmoothTrajectory",
    "Vibration",
    "WalkerConfig",
    "body_rates_from_euler",
    "generate_robot",
    "generate_walker",
    "rotations_from_euler",
    "stationary_intervals",
    "walk_straight",
]
