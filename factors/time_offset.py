"""Camera-IMU time offset from relative-pose rotations against the gyro.

Convention (as ``truth.time_offset_imu_s``): recorded IMU stamps = true time + offset. A body rotation
``R_k`` measured over camera times ``[t0, t1]`` must match the gyro integrated over recorded IMU times
``[t0 + offset, t1 + offset]``. The rotation vector of each short window is compared with the gyro's
integral (exact for a fixed axis, second order otherwise) under a truncated quadratic cost, searched
on a grid and refined by a parabola.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from hybrid_tio.core.conventions import NS_PER_S, adjoint, so3_log
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sequence import ImuData
from hybrid_tio.factors.graph_config import TimeOffsetConfig

MIN_COVERAGE = 0.9
"""Fraction of the windows a candidate offset's shifted IMU must cover for its cost to count."""
TRUNCATION = 25.0
"""Per-measurement cost cap (squared whitened residual): wrong offsets saturate, outliers stay bounded."""


@dataclass
class OffsetEstimate:
    """Result of the search. ``observable`` is False when the motion does not pin the offset."""

    offset_s: float
    observable: bool
    contrast: float
    """Median cost over the search range / best cost."""
    separation: float
    """(median cost - best cost) x windows: the summed chi-square the best offset saves."""
    used: int
    """Number of relative poses used."""
    found_s: float = 0.0
    """The search's best offset, s, whether trusted or not (``offset_s`` is 0 when it is not)."""
    inside: bool = False
    """The best offset lies inside the search range (one on its edge is no estimate)."""
    turning: int = 0
    """Relative poses turning by more than ``TimeOffsetConfig.turning_rad``."""
    span_s: float = 0.0
    """Time the relative poses used span, from the first one's start to the last one's end, s."""


def _gyro_integral(imu: ImuData) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative trapezoidal integral of the gyro, (t_s (N,), C (N, 3) rad), t relative to the first sample."""
    t = (imu.stamps_ns - imu.stamps_ns[0]) / NS_PER_S
    inc = 0.5 * (imu.gyro[1:] + imu.gyro[:-1]) * np.diff(t)[:, None]
    return t, np.vstack([np.zeros((1, 3)), np.cumsum(inc, axis=0)])


def offset_cost(meas: list[RelativePose], imu: ImuData, offsets_s: np.ndarray) -> np.ndarray:
    """Mean truncated whitened cost per candidate offset (s); inf where the shifted IMU covers under
    ``MIN_COVERAGE`` of the windows (a cost over a few windows, e.g. only a standstill, is no evidence)."""
    t, C = _gyro_integral(imu)
    t0 = np.array([m.t0_ns - imu.stamps_ns[0] for m in meas]) / NS_PER_S
    t1 = np.array([m.t1_ns - imu.stamps_ns[0] for m in meas]) / NS_PER_S
    r = np.array([so3_log(m.T[:3, :3]) for m in meas])
    var = np.array([max(np.trace(m.cov[:3, :3]) / 3.0, 1e-12) for m in meas])
    # a floor on the variance, relative to the typical window rotation, keeps near-noiseless sources usable
    var = np.maximum(var, (1e-3 * np.median(np.linalg.norm(r, axis=1)) + 1e-6) ** 2)
    a = t0[None, :] + offsets_s[:, None]
    b = t1[None, :] + offsets_s[:, None]
    valid = (a >= t[0]) & (b <= t[-1])
    pred = np.stack([np.interp(b, t, C[:, i]) - np.interp(a, t, C[:, i]) for i in range(3)], axis=-1)
    cost = np.minimum(np.sum((pred - r[None]) ** 2, axis=-1) / var[None], TRUNCATION)
    n = valid.sum(axis=1)
    mean = np.where(valid, cost, 0.0).sum(axis=1) / np.maximum(n, 1)
    return np.where(n >= MIN_COVERAGE * len(meas), mean, np.inf)


def estimate_time_offset(meas: list[RelativePose], imu: ImuData, cfg: TimeOffsetConfig,
                         min_turning: int = 0, min_separation_per_window: float | None = None) -> OffsetEstimate:
    """Search ``[-cfg.search_s, cfg.search_s]`` for the offset that best aligns rotations with the gyro.

    ``min_turning``: windows turning by more than ``cfg.turning_rad`` needed for an observable estimate
    (noisy sources such as image shifts need many; precise relative poses need none);
    ``min_separation_per_window``: the source's gap per window (None: ``cfg.min_separation_per_window``)."""
    per_window = cfg.min_separation_per_window if min_separation_per_window is None else min_separation_per_window
    if len(meas) < 3 or len(imu) < 2:
        return OffsetEstimate(0.0, False, 1.0, 0.0, len(meas))
    grid = np.arange(-cfg.search_s, cfg.search_s + 0.5 * cfg.coarse_step_s, cfg.coarse_step_s)
    cost = offset_cost(meas, imu, grid)
    finite = np.isfinite(cost)
    if not finite.any():
        return OffsetEstimate(0.0, False, 1.0, 0.0, len(meas))
    best = grid[int(np.argmin(cost))]
    step = cfg.coarse_step_s / 10.0
    fine = best + np.arange(-10, 11) * step
    fc = offset_cost(meas, imu, fine)
    j = int(np.clip(np.argmin(fc), 1, len(fine) - 2))
    c0, c1, c2 = fc[j - 1 : j + 2]
    den = c0 - 2 * c1 + c2
    shift = 0.5 * (c0 - c2) / den if np.isfinite(den) and den > 0 else 0.0
    offset = float(fine[j] + np.clip(shift, -1.0, 1.0) * step)
    med, best_cost = float(np.median(cost[finite])), max(float(fc[j]), 1e-12)
    separation = (med - best_cost) * len(meas)  # summed whitened cost the best offset saves over a typical one
    # A minimum on the edge of the search range is no estimate: the cost there averages over only the
    # windows the shifted IMU still covers, and the true minimum may lie outside.
    inside = abs(offset) < cfg.search_s - cfg.coarse_step_s
    turning = sum(1 for m in meas if np.linalg.norm(so3_log(m.T[:3, :3])) > cfg.turning_rad)
    span_s = (max(m.t1_ns for m in meas) - min(m.t0_ns for m in meas)) / NS_PER_S
    found = OffsetEstimate(0.0, False, med / best_cost, separation, len(meas), offset, inside, turning, span_s)
    return trusted(found, cfg, min_turning, per_window)


def trusted(est: OffsetEstimate, cfg: TimeOffsetConfig, min_turning: int,
            min_separation_per_window: float) -> OffsetEstimate:
    """``est`` with its search result judged again, without a new search: observable (and ``offset_s`` its
    ``found_s``) when inside the range with at least ``min_turning`` turning windows, a gap of
    ``cfg.min_separation`` in all and ``min_separation_per_window`` per window."""
    observable = (est.inside and est.turning >= min_turning and est.separation >= cfg.min_separation
                  and est.separation >= min_separation_per_window * est.used)
    return dataclasses.replace(est, offset_s=est.found_s if observable else 0.0, observable=observable)


def shift_imu(imu: ImuData, offset_s: float) -> ImuData:
    """IMU data on the true (camera) time axis: stamps - offset."""
    d = int(round(offset_s * NS_PER_S))
    return ImuData(imu.stamps_ns - d, imu.gyro, imu.accel, [(a - d, b - d) for a, b in imu.gaps])


def gyro_at(t_ns: np.ndarray, imu: ImuData) -> np.ndarray:
    """(N, 3) the gyro (rad s^-1, body) linearly interpolated at ``t_ns`` (N,) on ``imu``'s clock."""
    t = np.asarray(t_ns, dtype=np.float64)
    return np.stack([np.interp(t, imu.stamps_ns.astype(np.float64), imu.gyro[:, i]) for i in range(3)], axis=1)


def body_twists(t_ns: np.ndarray, poses: np.ndarray, imu: ImuData) -> np.ndarray:
    """(N, 6) body twists ``[omega_b, v_b]`` (rad s^-1, m s^-1; GTSAM order) at camera times ``t_ns`` (N,): the gyro
    on the camera clock (``imu``) interpolated there, and the velocity of the world poses ``poses`` (N, 4, 4) by
    central differences (one-sided at the ends) in each pose's body frame. N >= 2."""
    t = np.asarray(t_ns, dtype=np.float64)
    gyro = gyro_at(t, imu)
    v_world = np.gradient(poses[:, :3, 3], t / NS_PER_S, axis=0)
    return np.concatenate([gyro, np.einsum("nji,nj->ni", poses[:, :3, :3], v_world)], axis=1)


def offset_relative_covariance(T_rel: np.ndarray, xi0: np.ndarray, xi1: np.ndarray, sigma_s: float) -> np.ndarray:
    """(N, 6, 6) covariance, GTSAM tangent at each relative pose ``T_rel`` (N, 4, 4; ``T_0^-1 T_1``), that an error of
    ``sigma_s`` (s, one sigma) in the applied clock offset adds to it: with ``T_k -> T_k Exp(xi_k e)`` at both ends
    (``offset_pose_covariance``), ``T_rel -> T_rel Exp(J e)``, ``J = xi1 - Ad(T_rel^-1) xi0``, so it adds
    ``sigma^2 J J^T``. ``xi0``, ``xi1`` (N, 6) are the body twists at the two ends (``body_twists``)."""
    J = np.asarray(xi1, float) - np.stack([adjoint(np.linalg.inv(T)) @ x for T, x in zip(T_rel, xi0)])
    return sigma_s**2 * np.einsum("ni,nj->nij", J, J)


def offset_pose_covariance(t_ns: np.ndarray, poses: np.ndarray, vels: np.ndarray, gyro_bias: np.ndarray,
                           imu: ImuData, sigma_s: float) -> np.ndarray:
    """(N, 6, 6) covariance, GTSAM Pose3 tangent [rotation, translation] in the body frame, that an error of
    ``sigma_s`` (s, one sigma) in the applied offset adds to the keyframe poses ``poses`` (N, 4, 4) at camera times
    ``t_ns``: the IMU-driven state output at camera time t is the motion at t + error, ``T(t) Exp(xi error)`` with
    ``xi = [omega_b, R^T v]``, so it adds ``sigma^2 xi xi^T``. ``omega_b`` is the gyro on the camera clock
    (``imu``) interpolated at t minus ``gyro_bias`` (N, 3), ``v`` the world velocity ``vels`` (N, 3, m s^-1)."""
    t = np.asarray(t_ns, dtype=np.float64)
    gyro = gyro_at(t, imu)
    xi = np.concatenate([gyro - gyro_bias, np.einsum("nji,nj->ni", poses[:, :3, :3], vels)], axis=1)
    return sigma_s**2 * np.einsum("ni,nj->nij", xi, xi)
