"""Strapdown inertial navigation: static initialisation, mechanisation, and the IMU-only baseline
(``run --mode imu``), the floor every fused method must beat.

Frames: the IMU frame is the body frame; ``R`` is ``R_world_imu``; world z-up with gravity
``GRAVITY_W``; ``v``/``p`` are the IMU's velocity (m s^-1) and position (m) in the world. The start
defines the world's origin and yaw (yaw is unobservable from a static IMU).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_tio.core.config_tree import with_overrides
from hybrid_tio.core.conventions import GRAVITY_W, gravity_aligned_rotation, make_T, ns_to_s, so3_exp
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions
from hybrid_tio.core.events import EventType, RunEvent, event
from hybrid_tio.core.sensors import ImuSensor
from hybrid_tio.core.sequence import SATURATION_FRACTION, ImuData, Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.factors.baseline_config import StaticInitConfig, StrapdownConfig
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.factors.zv_detectors import detect, resolve_sigmas, runs


@dataclass
class StaticInit:
    """Result of the static initialisation."""

    R: np.ndarray
    """R_world_imu at the end of the still window (yaw = 0)."""
    gyro_bias: np.ndarray
    """Mean gyro over the window, rad s^-1."""
    index: int
    """Index of the last sample of the window: integration starts there."""
    t0_ns: int
    """Start of the window, ns."""


def static_init(imu: ImuData, sensor: ImuSensor, cfg: StaticInitConfig, where: str) -> StaticInit:
    """Roll, pitch and gyro bias from the first still window of at least ``cfg.window_s``.

    Raises ``DataError`` (naming ``where``) when no such window exists in the first ``cfg.search_s``.
    """
    t = imu.stamps_ns
    n_search = int(np.searchsorted(t, t[0] + int(cfg.search_s * 1e9)))
    acc, gyr = imu.accel[:n_search], imu.gyro[:n_search]
    sa, sg = resolve_sigmas(cfg.detector, sensor.accel_noise_density, sensor.gyro_noise_density, sensor.rate_hz)
    _, still = detect(acc, gyr, sensor.rate_hz, sa, sg, cfg.detector)
    need = max(2, int(cfg.window_s * sensor.rate_hz))
    for s, e in zip(*runs(still)):
        if e - s >= need:
            R = gravity_aligned_rotation(acc[s:e].mean(axis=0))
            return StaticInit(R, gyr[s:e].mean(axis=0), e - 1, int(t[s]))
    raise DataError(where, f"no still window of {cfg.window_s} s in the first {cfg.search_s} s: "
                           "cannot initialise roll/pitch", t_ns=int(t[0]))


def mechanise_step(R: np.ndarray, v: np.ndarray, p: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                   dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One strapdown step with bias-corrected gyro (rad s^-1) and specific force (m s^-2) over ``dt`` s.

    Rotation by the exact exponential (two half steps: ``Exp(w dt) = Exp(w dt / 2)^2``); specific force rotated at
    the mid-step attitude. Returns (R, v, p, f_world) where f_world is the world specific force used (for the EKF
    Jacobian).
    """
    half = so3_exp(gyro * (0.5 * dt))
    R_mid = R @ half
    f_w = R_mid @ accel
    a = f_w + GRAVITY_W
    p = p + v * dt + 0.5 * a * dt * dt
    v = v + a * dt
    return R_mid @ half, v, p, f_w


def gyro_rotation(imu: ImuData, t0_ns: int, t1_ns: int, gyro_bias: np.ndarray) -> np.ndarray:
    """``R_imu(t0)_imu(t1)``: bias-corrected gyro integrated over ``[t0, t1]`` (samples resampled at the ends)."""
    inner = imu.stamps_ns[(imu.stamps_ns > t0_ns) & (imu.stamps_ns < t1_ns)]
    knots = np.concatenate([[t0_ns], inner, [t1_ns]]).astype(np.int64)
    g, _ = imu.resample(knots)
    w = 0.5 * (g[1:] + g[:-1]) - gyro_bias
    R = np.eye(3)
    for wk, dt in zip(w, np.diff(knots) * 1e-9):
        R = R @ so3_exp(wk * dt)
    return R


def saturation_events(imu: ImuData, sensor: ImuSensor, stream: str) -> list[RunEvent]:
    """``imu_saturated`` events for runs of samples at the sensor's range (used, but flagged). The reader's
    repairs of the input (dropped rows, long gaps) are the runner's to record, the same for every mode."""
    events = []
    sat = ((np.abs(imu.gyro) >= SATURATION_FRACTION * sensor.saturation_gyro).any(axis=1)
           | (np.abs(imu.accel) >= SATURATION_FRACTION * sensor.saturation_accel).any(axis=1))
    for s, e in zip(*runs(sat)):
        events.append(event(EventType.IMU_SATURATED, ns_to_s(int(imu.stamps_ns[s])), ns_to_s(int(imu.stamps_ns[e - 1])),
                            stream=stream, samples=int(e - s)))
    return events


def static_init_event(init: StaticInit, imu: ImuData) -> RunEvent:
    """The ``static_init`` event: the still window, up to its last sample (where integration starts)."""
    t_end = ns_to_s(int(imu.stamps_ns[init.index]))
    return event(EventType.STATIC_INIT, ns_to_s(init.t0_ns), t_end, gyro_bias=init.gyro_bias.tolist())


def output_stamps(t0_ns: int, t1_ns: int, rate_hz: float) -> np.ndarray:
    """Output stamps (ns) from ``t0_ns`` to ``t1_ns`` at ``rate_hz``."""
    step = int(round(1e9 / rate_hz))
    return np.arange(int(t0_ns), int(t1_ns) + 1, step, dtype=np.int64)


def integrate(imu: ImuData, init: StaticInit, out_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Strapdown from the end of the still window with constant gyro bias and zero accel bias.

    Returns (stamps_ns (M,), R (M,3,3), p (M,3)) at the IMU sample at or just before each output stamp.
    """
    R, v, p = init.R.copy(), np.zeros(3), np.zeros(3)
    t = imu.stamps_ns
    ts, Rs, ps = np.empty(len(out_ns), np.int64), np.empty((len(out_ns), 3, 3)), np.empty((len(out_ns), 3))
    j = 0
    for k in range(init.index, len(t)):
        if k > init.index:
            dt = (t[k] - t[k - 1]) * 1e-9
            R, v, p, _ = mechanise_step(R, v, p, imu.gyro[k - 1] - init.gyro_bias, imu.accel[k - 1], dt)
        while j < len(out_ns) and (k + 1 == len(t) or t[k + 1] > out_ns[j]):
            ts[j], Rs[j], ps[j] = t[k], R, p
            j += 1
    keep = np.r_[True, np.diff(ts[:j]) > 0]
    return ts[:j][keep], Rs[:j][keep], ps[:j][keep]


def estimate_imu(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    """IMU-only strapdown of the body IMU from a static start (roll, pitch, gyro bias)."""
    cfg = with_overrides(StrapdownConfig(), opts.params)
    clock = on_camera_clock(seq, cfg.clock)
    seq = clock.seq
    init = static_init(seq.imu, seq.sensors.imu, cfg.init, str(seq.root / "imu" / "data.csv"))
    out_ns = output_stamps(int(seq.imu.stamps_ns[init.index]), int(seq.imu.stamps_ns[-1]), cfg.output_rate_hz)
    ts, Rs, ps = integrate(seq.imu, init, out_ns)
    poses = np.stack([make_T(R, p) for R, p in zip(Rs, ps)])
    events = saturation_events(seq.imu, seq.sensors.imu, "imu")
    events += [static_init_event(init, seq.imu), clock.event]
    traj = Trajectory(ns_to_s(ts), poses)
    info = {"estimator": "strapdown", "imu_samples": len(seq.imu), **clock.info()}
    return EstimatorOutput(traj, "ok", events, info=info, config=cfg)
