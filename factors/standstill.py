"""Stationarity of keyframe intervals (body IMU, wheels) and the standstill factors.

The per-sample detector is the ZUPT INS's (``hybrid_tio.factors.zv_detectors``) with a body-IMU
setting. A keyframe interval is still only when (nearly) all of its own samples are still: the
decision has no memory, so a long pause can never hold the state "stationary" past the start of motion.

Neither the IMU nor the wheels see a smooth start or stop: SHOE sees only the specific force's
direction change and the rate, and a few wheel samples average too little noise away, so a robot
ramping its speed looks still for tens of ms (the simulated robot was at 1-3 cm/s at the first and last
keyframes of its detected pauses, 10-30 sigma of the zero-velocity factor). Still runs are therefore
shortened by ``edge_margin_s`` at both ends (``shrink_runs``).
"""
from __future__ import annotations

import gtsam
import numpy as np

from hybrid_tio.core.sensors import ImuSensor, WheelSensor
from hybrid_tio.core.sequence import ImuData, WheelData
from hybrid_tio.factors.graph_config import StandstillConfig
from hybrid_tio.factors.zv_detectors import detect, resolve_sigmas


def imu_still_mask(imu: ImuData, sensor: ImuSensor, cfg: StandstillConfig) -> np.ndarray:
    """Per-sample zero-velocity mask (N,) of the body IMU."""
    sa, sg = resolve_sigmas(cfg.detector, sensor.accel_noise_density, sensor.gyro_noise_density, sensor.rate_hz)
    _, mask = detect(imu.accel, imu.gyro, sensor.rate_hz, sa, sg, cfg.detector)
    return mask


def shrink_runs(flags: np.ndarray, edges_ns: np.ndarray, margin_s: float) -> np.ndarray:
    """Per-interval ``flags`` (K-1,) over ``edges_ns`` (K,) with every True run shortened by ``margin_s``
    at both ends: an interval stays True only when its run reaches at least ``margin_s`` beyond both of
    its edges. A run touching the first or last edge is not shortened there (nothing is known beyond)."""
    flags = np.asarray(flags, bool)
    out = np.zeros_like(flags)
    margin_ns = margin_s * 1e9
    f = np.concatenate([[False], flags, [False]]).astype(np.int8)
    for a, b in zip(np.flatnonzero(np.diff(f) == 1), np.flatnonzero(np.diff(f) == -1)):  # intervals a..b-1
        lo = edges_ns[a] + (margin_ns if a > 0 else 0)
        hi = edges_ns[b] - (margin_ns if b < len(flags) else 0)
        k = np.arange(a, b)
        out[k] = (edges_ns[k] >= lo) & (edges_ns[k + 1] <= hi)
    return out


def wheel_still_intervals(edges_ns: np.ndarray, wheel: WheelData, sensor: WheelSensor,
                          cfg: StandstillConfig) -> np.ndarray:
    """Per interval ``[edges[k], edges[k+1]]`` (K-1,) bool: the mean wheel speed and yaw rate are within
    ``cfg.wheel_sigmas`` standard errors of zero (sensor noise / sqrt(samples)); False without samples."""
    lo = np.searchsorted(wheel.stamps_ns, edges_ns[:-1], side="left")
    hi = np.searchsorted(wheel.stamps_ns, edges_ns[1:], side="right")
    n = hi - lo
    cv = np.concatenate([[0.0], np.cumsum(wheel.v)])
    cw = np.concatenate([[0.0], np.cumsum(wheel.omega)])
    m = np.maximum(n, 1)
    v, w = (cv[hi] - cv[lo]) / m, (cw[hi] - cw[lo]) / m
    k = cfg.wheel_sigmas / np.sqrt(m)
    return (n > 0) & (np.abs(v) < k * sensor.speed_noise) & (np.abs(w) < k * sensor.yaw_rate_noise)


def interval_fraction(stamps_ns: np.ndarray, mask: np.ndarray, edges_ns: np.ndarray) -> np.ndarray:
    """Fraction of samples in each interval ``[edges[k], edges[k+1]]`` that are True (0 when empty), (K-1,)."""
    c = np.concatenate([[0], np.cumsum(mask.astype(np.int64))])
    lo = np.searchsorted(stamps_ns, edges_ns[:-1], side="left")
    hi = np.searchsorted(stamps_ns, edges_ns[1:], side="right")
    n = hi - lo
    return np.where(n > 0, (c[hi] - c[lo]) / np.maximum(n, 1), 0.0)


def still_intervals(edges_ns: np.ndarray, imu: ImuData, imu_mask: np.ndarray, cfg: StandstillConfig,
                    wheel: tuple[WheelData, WheelSensor] | None = None) -> np.ndarray:
    """Per keyframe interval (K-1,) bool: still by the IMU and, on a robot, by the wheels too, with the
    runs shortened by ``cfg.edge_margin_s`` (``shrink_runs``). A robot driving straight at constant speed
    looks still to an IMU (gravity only, no rotation): the wheels veto it."""
    still = interval_fraction(imu.stamps_ns, imu_mask, edges_ns) >= cfg.min_fraction
    if wheel is not None:
        still &= wheel_still_intervals(edges_ns, *wheel, cfg)
    return shrink_runs(still, edges_ns, cfg.edge_margin_s)


def standstill_factors(x_prev: int, x_cur: int, v_cur: int, cfg: StandstillConfig) -> list[gtsam.NonlinearFactor]:
    """Zero-velocity prior on ``v_cur`` and a no-motion ``BetweenFactorPose3(x_prev, x_cur, identity)``."""
    v_noise = gtsam.noiseModel.Isotropic.Sigma(3, cfg.vel_sigma_mps)
    p_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[cfg.rot_sigma_rad] * 3, [cfg.pos_sigma_m] * 3])
    return [gtsam.PriorFactorVector(v_cur, np.zeros(3), v_noise),
            gtsam.BetweenFactorPose3(x_prev, x_cur, gtsam.Pose3(), p_noise)]


def runs_of(flags: np.ndarray, edges_s: np.ndarray) -> list[tuple[float, float]]:
    """Time spans (s) of the True runs of per-interval ``flags`` over interval edges ``edges_s``."""
    f = np.concatenate([[False], np.asarray(flags, bool), [False]])
    d = np.diff(f.astype(np.int8))
    return [(float(edges_s[s]), float(edges_s[e])) for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]
