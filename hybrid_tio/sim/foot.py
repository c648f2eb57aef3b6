"""Foot-mounted IMU motion: a gait with true zero-velocity stance phases, following a floor track.

Public API::

    foot = simulate_gait(ground, GaitConfig(), rng)    # FootTrajectory (a SmoothTrajectory)
    foot.stance                                        # [(t_start_s, t_end_s)] true stance intervals
    imu = imu_from_trajectory(foot, t_s, cfg, rng)     # the foot IMU (hybrid_tio.sim.inertial)

``ground`` is any ``SmoothTrajectory`` whose horizontal motion and yaw are the walker's floor track
(``Motion.ground`` from ``generate_walker``, or e.g. ``walk_straight(...)``). The foot (frame: x
forward along the foot, y left, z up; the IMU sits on it) rests on a footprint during stance, which
lasts ``stance_fraction`` of each stride and is extended while the walker stands; in swing it moves to
the next footprint with a trapezoidal speed profile (raised-cosine ramps), lifts and pitches (toe-off
nose-down, heel-strike nose-up). Position, yaw, lift and pitch are all C2, so accelerations are
continuous. Peak swing speed is ``v / ((1 - stance_fraction) (1 - ramp_fraction))``, i.e. about
3.6 m/s at 1 m/s walking speed with the defaults.

A real stance is not exactly still, and a simulator whose foot is would flatter zero-velocity updates, so two
small effects are added on top (both C2, so the IMU stays exactly consistent with ``foot_groundtruth``):

* **Stance micro-motion**: during each stance the foot sways and rolls by a random amount that rises and falls
  as ``sin^4`` over the stance (std ``stance_sway_m`` = 1 mm horizontally, half that vertically, and
  ``stance_roll_deg`` = 0.3 deg per axis): the load moving from heel to forefoot and the shoe sole compressing
  shift a shoe-top IMU by millimetres and tilt it by a fraction of a degree. In a 0.4 s stance that is a few
  mm/s of velocity and about 0.1-0.3 m/s^2 of acceleration, the order of the residual motion zero-velocity
  detectors are tuned to tolerate.
* **Heel-strike shock**: at each landing the IMU rings as a damped oscillation (``heel_strike_hz`` = 40 Hz,
  envelope ``(u/tau)^2 exp(-u/tau)`` with ``heel_strike_decay_s`` = 4 ms, so it is over within about 50 ms),
  mostly vertical with a 0.4 share along the foot, and a 0.5 deg pitch ring (foot slap). Its acceleration peak
  is ``heel_strike_g`` = 3 g scaled per step by U(0.67, 1.33), i.e. 2-4 g: published foot-mounted IMU records
  of walking show heel-strike peaks of 2-5 g. Velocity stays below about 0.1 m/s, and the shock starts the
  stance: ``stance`` intervals are the foot-flat phases, shock included, as a hand-labelled data set would
  have them.

Setting ``stance_sway_m``, ``stance_roll_deg`` and ``heel_strike_g`` to 0 gives the exactly still stance. Figure:
``python benchmarks/sim_fidelity.py`` writes ``runs/sim_fidelity/stance.png`` (and the peaks, speeds and offsets).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from hybrid_tio.core.conventions import GRAVITY
from hybrid_tio.sim.motion import SmoothTrajectory

_SHOCK_WINDOW = 25.0  # the shock is evaluated for 25 envelope time constants after landing (then < 1e-6 of peak)
_SHOCK_FORWARD = 0.4  # share of the shock along the foot (the rest is vertical)
_SHOCK_PITCH_DEG = 0.5  # peak pitch of the ring (foot slap) at a 3 g shock, deg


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
    stance_sway_m: float = 0.001
    """Std of the stance micro-motion per horizontal axis, m (vertical: half of it); see the module doc."""
    stance_roll_deg: float = 0.3
    """Std of the stance micro-rotation per axis (roll, pitch, yaw), deg."""
    heel_strike_g: float = 3.0
    """Mean acceleration peak of the heel-strike shock, in g (9.80665 m s^-2); each step U(0.67, 1.33) of it."""
    heel_strike_hz: float = 40.0
    """Ringing frequency of the heel-strike shock, Hz."""
    heel_strike_decay_s: float = 0.004
    """Time constant of the shock envelope (u/tau)^2 exp(-u/tau), s (peak at 2 tau after landing)."""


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


def _ring(u: np.ndarray, tau: float, omega: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """h(u) = e(u) sin(omega u), e(u) = (u/tau)^2 exp(-u/tau) for u >= 0 (s), and its first two derivatives:
    zero with both derivatives at u = 0, so a shock starting at landing keeps the motion C2."""
    x = u / tau
    ex = np.exp(-x)
    e, de, dde = x * x * ex, (2 * x - x * x) * ex / tau, (2 - 4 * x + x * x) * ex / tau**2
    sn, cs = np.sin(omega * u), np.cos(omega * u)
    return e * sn, de * sn + e * omega * cs, dde * sn + 2 * de * omega * cs - e * omega**2 * sn


@lru_cache(maxsize=8)
def _ring_peaks(tau: float, omega: float) -> tuple[float, float]:
    """max |h(u)| and max |h''(u)| of ``_ring``, to scale a shock to a given angle or acceleration peak."""
    h, _, ddh = _ring(np.linspace(0.0, _SHOCK_WINDOW * tau, 20001), tau, omega)
    return float(np.abs(h).max()), float(np.abs(ddh).max())


def _bump(u: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sin^4(pi u) on u in [0, 1] over a stance of T s, and its time derivatives: 0 with both derivatives at the
    ends."""
    sn, cs = np.sin(np.pi * u), np.cos(np.pi * u)
    return sn**4, 4 * np.pi * sn**3 * cs / T, 4 * np.pi**2 * sn**2 * (3 * cs**2 - sn**2) / T**2


class FootTrajectory(SmoothTrajectory):
    """Piecewise motion: at footprint k during stance k (plus micro-motion and the landing shock), swing k from
    footprint k to k+1."""

    def __init__(self, t_start: float, t_end: float, footprints: np.ndarray, yaws: np.ndarray, swings: np.ndarray,
                 cfg: GaitConfig, sway: np.ndarray | None = None, shock_scale: np.ndarray | None = None):
        """``footprints`` (K,3) m, ``yaws`` (K,) rad, ``swings`` (K-1,2) [t0, t1] s between stances; ``sway``
        (K, 6) stance micro-motion amplitudes (m, m, m, rad, rad, rad) per stance and ``shock_scale`` (K-1,)
        heel-strike peak factors per landing (None: still stances, no shocks)."""
        self.t_start, self.t_end = float(t_start), float(t_end)
        self.footprints, self.yaws, self.swings, self.cfg = footprints, yaws, swings, cfg
        steps = np.linalg.norm(np.diff(footprints[:, :2], axis=0), axis=1)
        self._scale = np.clip(steps / 1.0, 0.0, 1.5)  # lift and pitch grow with step length (1 at 1 m)
        starts = np.concatenate([[self.t_start], swings[:, 1]]) if len(swings) else np.array([self.t_start])
        ends = np.concatenate([swings[:, 0], [self.t_end]]) if len(swings) else np.array([self.t_end])
        self._stance_bounds = np.column_stack([starts, ends])
        self.stance: list[tuple[float, float]] = [(float(a), float(b)) for a, b in zip(starts, ends) if b > a]
        self._sway = np.zeros((len(footprints), 6)) if sway is None else np.asarray(sway, np.float64)
        self._shock = np.zeros(len(swings)) if shock_scale is None else np.asarray(shock_scale, np.float64)

    def _stance_motion(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """Micro-motion and heel-strike shocks: (dp, dv, da, drpy, ddrpy, dddrpy), each (N, 3)."""
        n = len(t)
        out = [np.zeros((n, 3)) for _ in range(6)]
        k = np.searchsorted(self._stance_bounds[:, 0], t, side="right") - 1
        a, b = self._stance_bounds[np.maximum(k, 0)].T
        on = (k >= 0) & (t < b) & (b > a) & self._sway[np.maximum(k, 0)].any(axis=1)
        if on.any():
            T = (b - a)[on]
            w = _bump((t[on] - a[on]) / T, T)
            amp = self._sway[k[on]]
            for d in range(3):
                out[d][on] += amp[:, :3] * w[d][:, None]
                out[3 + d][on] += amp[:, 3:] * w[d][:, None]
        c = self.cfg
        if len(self.swings) and c.heel_strike_g > 0 and self._shock.any():
            tau, omega = c.heel_strike_decay_s, 2 * np.pi * c.heel_strike_hz
            j = np.searchsorted(self.swings[:, 1], t, side="right") - 1
            u = t - self.swings[np.maximum(j, 0), 1]
            on = (j >= 0) & (u < _SHOCK_WINDOW * tau)
            if on.any():
                h_max, ddh_max = _ring_peaks(tau, omega)
                g = c.heel_strike_g * self._shock[j[on]]  # this landing's peak, g
                yaw = self.yaws[j[on] + 1]
                axis = np.column_stack([_SHOCK_FORWARD * np.cos(yaw), _SHOCK_FORWARD * np.sin(yaw), np.ones(len(yaw))])
                axis /= np.hypot(_SHOCK_FORWARD, 1.0)
                lin, ang = g * GRAVITY / ddh_max, np.deg2rad(_SHOCK_PITCH_DEG) * g / 3.0 / h_max  # m, rad per unit h
                h = _ring(u[on], tau, omega)
                for d in range(3):
                    out[d][on] += (lin * h[d])[:, None] * axis
                    out[3 + d][on, 1] += ang * h[d]
        return tuple(out)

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
        for x, dx in zip((p, v, a, rpy, drpy, ddrpy), self._stance_motion(t)):
            x += dx
        return p, v, a, rpy, drpy, ddrpy


def simulate_gait(ground: SmoothTrajectory, cfg: GaitConfig, rng: np.random.Generator,
                  grid_hz: float = 100.0) -> FootTrajectory:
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
        yaw_error = np.deg2rad(cfg.placement_yaw_deg) * rng.standard_normal()
        return np.array([xy[0], xy[1], cfg.ankle_height_m]), yaw + yaw_error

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
    # drawn after the footprints, so that the footprints do not depend on these settings
    sway = rng.standard_normal((len(prints), 6)) * np.r_[[1.0, 1.0, 0.5] * np.array(cfg.stance_sway_m),
                                                          np.full(3, np.deg2rad(cfg.stance_roll_deg))]
    shock = rng.uniform(0.67, 1.33, len(swings))
    return FootTrajectory(ground.t_start, ground.t_end, np.array(prints), yaw_arr, np.array(swings).reshape(-1, 2), cfg,
                          sway=sway, shock_scale=shock)


__all__ = ["FootTrajectory", "GaitConfig", "simulate_gait"]
