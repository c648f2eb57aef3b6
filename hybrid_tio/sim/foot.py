"""Foot-mounted IMU motion: a gait with true zero-velocity stance phases, following a floor track.

Public API::

    foot = simulate_gait(ground, GaitConfig(), rng)    # FootTrajectory (a SmoothTrajectory)
    foot.stance                                        # [(t_start_s, t_end_s)] true stance intervals
    imu = imu_from_trajectory(foot, t_s, cfg, rng)     # the foot IMU (hybrid_tio.sim.inertial)

``ground`` is any ``SmoothTrajectory`` whose horizontal motion and yaw are the walker's floor track
(``Motion.ground`` from ``generate_walker``, or e.g. ``walk_straight(...)``). The foot (frame: x
forward along the foot, y left, z up; the IMU sits on it) is exactly still during stance, which
lasts ``stance_fraction`` of each stride and is extended while the walker stands; in swing it moves to
the next footprint with a trapezoidal speed profile (raised-cosine ramps), lifts and pitches (toe-off
nose-down, heel-strike nose-up). Position, yaw, lift and pitch are all C2, so accelerations are
continuous. Peak swing speed is ``v / ((1 - stance_fraction) (1 - ramp_fraction))``, i.e. about
3.6 m/s at 1 m/s walking speed with the defaults.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_tio.sim.motion import SmoothTrajectory


@dataclass
class GaitConfig:
    """Gait of the foot carrying the foot IMU."""

    stance_fraction: float = 0.6
    """Share of each stride cycle with the foot flat and still (normal walking: about 60 %)."""
    ramp_fraction: float = 0.3
    """Share of the swing spent accelerating (and, at its end, decelerating), in (0, 0.5]."""
    cadence_base_hz: float = 1.0
    """Step frequency at zero speed, Hz (step frequency = base + slope * speed)."""
    cadence_slope: float = 0.65
    """Increase of step frequency with walking speed, Hz per m s^-1 (1.65 Hz at 1 m/s)."""
    stop_speed_mps: float = 0.1
    """The foot stays in stance while the floor track is slower than this, m s^-1."""
    lift_m: float = 0.10
    """Peak foot lift during swing, m."""
    pitch_deg: float = 35.0
    """Peak foot pitch in swing (toe-off / heel strike), deg."""
    lateral_offset_m: float = 0.09
    """Footprint offset to the right of the floor track, m."""
    ankle_height_m: float = 0.08
    """Height of the foot IMU above the floor in stance, m."""
    placement_noise_m: float = 0.01
    """Std of the random footprint placement error, m."""
    placement_yaw_deg: float = 3.0
    """Std of the random footprint yaw error, deg."""


def _swing_profile(u: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S(u), S'(u), S''(u) on [0, 1]: 0 -> 1 with trapezoidal speed and raised-cosine ramps of width r."""
    norm = 1.0 - r
    uu = np.minimum(u, 1.0 - u)  # symmetric about 1/2
    ramp = uu < r
    w = np.where(ramp, 0.5 * (1 - np.cos(np.pi * uu / r)), 1.0)
    dw = np.where(ramp, 0.5 * np.pi / r * np.sin(np.pi * uu / r), 0.0) * np.where(u <= 0.5, 1.0, -1.0)
    half = np.where(ramp, 0.5 * (uu - r / np.pi * np.sin(np.pi * uu / r)), 0.5 * r + (uu - r))
    S = np.where(u <= 0.5, half / norm, 1.0 - half / norm)
    return S, w / norm, dw / norm


class FootTrajectory(SmoothTrajectory):
    """Piecewise motion: still at footprint k during stance k, swing k from footprint k to k+1."""

    def __init__(self, t_start: float, t_end: float, footprints: np.ndarray, yaws: np.ndarray, swings: np.ndarray, cfg: GaitConfig):
        """``footprints`` (K,3) m, ``yaws`` (K,) rad, ``swings`` (K-1,2) [t0, t1] s between stances."""
        self.t_start, self.t_end = float(t_start), float(t_end)
        self.footprints, self.yaws, self.swings, self.cfg = footprints, yaws, swings, cfg
        steps = np.linalg.norm(np.diff(footprints[:, :2], axis=0), axis=1)
        self._scale = np.clip(steps / 1.0, 0.0, 1.5)  # lift and pitch grow with step length (1 at 1 m)
        starts = np.concatenate([[self.t_start], swings[:, 1]]) if len(swings) else np.array([self.t_start])
        ends = np.concatenate([swings[:, 0], [self.t_end]]) if len(swings) else np.array([self.t_end])
        self.stance: list[tuple[float, float]] = [(float(a), float(b)) for a, b in zip(starts, ends) if b > a]

    def _euler_state(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        n = len(t)
        p = np.empty((n, 3))
        v, a = np.zeros((n, 3)), np.zeros((n, 3))
        rpy, drpy, ddrpy = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        j = np.searchsorted(self.swings[:, 0], t, side="right") - 1 if len(self.swings) else np.full(n, -1)
        in_swing = (j >= 0) & (t < self.swings[np.maximum(j, 0), 1]) if len(self.swings) else np.zeros(n, bool)
        stance_idx = np.where(in_swing, 0, j + 1)
        st = ~in_swing
        p[st] = self.footprints[stance_idx[st]]
        rpy[st, 2] = self.yaws[stance_idx[st]]
        if in_swing.any():
            js = j[in_swing]
            t0, t1 = self.swings[js, 0], self.swings[js, 1]
            T = t1 - t0
            u = (t[in_swing] - t0) / T
            S, dS, ddS = _swing_profile(u, self.cfg.ramp_fraction)
            d = self.footprints[js + 1] - self.footprints[js]
            dyaw = self.yaws[js + 1] - self.yaws[js]
            p[in_swing] = self.footprints[js] + d * S[:, None]
            v[in_swing] = d * (dS / T)[:, None]
            a[in_swing] = d * (ddS / T**2)[:, None]
            rpy[in_swing, 2] = self.yaws[js] + dyaw * S
            drpy[in_swing, 2] = dyaw * dS / T
            ddrpy[in_swing, 2] = dyaw * ddS / T**2
            sc = self._scale[js]
            s1, c1 = np.sin(np.pi * u), np.cos(np.pi * u)
            h = self.cfg.lift_m * sc
            p[in_swing, 2] += h * s1**4
            v[in_swing, 2] += h * 4 * np.pi * s1**3 * c1 / T
            a[in_swing, 2] += h * 4 * np.pi**2 * s1**2 * (3 * c1**2 - s1**2) / T**2
            A = np.deg2rad(self.cfg.pitch_deg) * sc
            s2, c2 = np.sin(2 * np.pi * u), np.cos(2 * np.pi * u)
            rpy[in_swing, 1] = A * s2 * s1**2
            drpy[in_swing, 1] = A * np.pi * (2 * c2 * s1**2 + s2**2) / T
            ddrpy[in_swing, 1] = A * np.pi**2 * (6 * s2 * c2 - 4 * s2 * s1**2) / T**2
        return p, v, a, rpy, drpy, ddrpy


def simulate_gait(ground: SmoothTrajectory, cfg: GaitConfig, rng: np.random.Generator, grid_hz: float = 100.0) -> FootTrajectory:
    """Right-foot gait along the floor track ``ground`` over its whole time span (see module doc)."""
    if not 0.0 < cfg.stance_fraction < 1.0 or not 0.0 < cfg.ramp_fraction <= 0.5:
        raise ValueError("stance_fraction must be in (0, 1) and ramp_fraction in (0, 0.5]")
    tg = np.arange(ground.t_start, ground.t_end, 1.0 / grid_hz)
    kin = ground.kinematics(tg)
    speed = np.linalg.norm(kin.v[:, :2], axis=1)
    yaw_track = ground.euler(tg)[:, 2]

    def period(t: float) -> float:  # stride period (two steps), s
        return 2.0 / (cfg.cadence_base_hz + cfg.cadence_slope * float(np.interp(t, tg, speed)))

    def footprint(t: float) -> tuple[np.ndarray, float]:
        xy = np.array([np.interp(t, tg, kin.p[:, 0]), np.interp(t, tg, kin.p[:, 1])])
        yaw = float(np.interp(t, tg, yaw_track))
        right = np.array([np.sin(yaw), -np.cos(yaw)])
        xy = xy + right * cfg.lateral_offset_m + rng.standard_normal(2) * cfg.placement_noise_m
        return np.array([xy[0], xy[1], cfg.ankle_height_m]), yaw + np.deg2rad(cfg.placement_yaw_deg) * rng.standard_normal()

    moving = speed >= cfg.stop_speed_mps
    prints, yaws, swings = [], [], []
    p0, y0 = footprint(ground.t_start)
    prints.append(p0)
    yaws.append(y0)
    t = ground.t_start  # start of the current stance
    while True:
        T = period(t)
        end = t + cfg.stance_fraction * T
        i = int(np.searchsorted(tg, end))
        if i < len(tg) and not moving[i]:  # standing: stay in stance until walking resumes
            nxt = np.flatnonzero(moving[i:])
            if not len(nxt):
                break
            end = float(tg[i + nxt[0]])
        T = period(end)
        land = end + (1.0 - cfg.stance_fraction) * T
        if land + 0.5 * cfg.stance_fraction * T >= ground.t_end:
            break
        p, y = footprint(land + 0.5 * cfg.stance_fraction * T)
        prints.append(p)
        yaws.append(y)
        swings.append((end, land))
        t = land
    yaw_arr = np.unwrap(np.array(yaws)) if len(yaws) > 1 else np.array(yaws)
    return FootTrajectory(ground.t_start, ground.t_end, np.array(prints), yaw_arr, np.array(swings).reshape(-1, 2), cfg)


__all__ = ["GaitConfig", "FootTrajectory", "simulate_gait"]
