"""ZUPT-aided INS on the foot-mounted IMU (``run --mode zupt``): a 15-state error-state EKF.

Error state ``dx = [dp, dv, dtheta, db_a, db_g]`` (world-frame attitude error, ``R = Exp(dtheta) R_hat``),
``F = I + Fc dt`` (:func:`error_transition`) with ``Fc[dp,dv] = I``, ``Fc[dv,dtheta] = -[f_w]x``,
``Fc[dv,db_a] = -R``, ``Fc[dtheta,db_g] = -R``; predict/update with filterpy's ``predict``/``update``. During
detected stance the measurement is ``v = 0``: ``H = [0 I 0 0 0]``, ``z = -v_hat``, ``R = zupt_sigma^2 I``.

Observability: position, velocity, roll, pitch and (with the rotation of gait) the accelerometer
biases are corrected; **yaw is unobservable** from ZUPTs, so the heading drifts with the vertical
gyro bias (an error of b rad/s gives b*t rad after t s, i.e. a lateral error ~ b*t*d/2 after a
straight walk of d m). The reported yaw sigma grows accordingly.

Output: the foot IMU's track (position and INS heading) at ``output_rate_hz``. It is the *foot*,
0.1-0.3 m from the hand-held body, so score it against the body's ground truth horizontally and
expect a sub-metre floor from that offset.
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import predict, update

from hybrid_tio.core.config_tree import with_overrides
from hybrid_tio.core.conventions import make_T, ns_to_s, skew, so3_exp
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions
from hybrid_tio.core.events import EventType, event
from hybrid_tio.core.sensors import ImuSensor
from hybrid_tio.core.sequence import LONG_IMU_GAP_S, ImuData, Sequence
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.factors.baseline_config import EkfConfig, ZuptConfig
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.factors.strapdown import (
    StaticInit,
    mechanise_step,
    output_stamps,
    saturation_events,
    static_init,
    static_init_event,
)
from hybrid_tio.factors.zv_detectors import detect, resolve_sigmas, runs

P, V, TH, BA, BG = (slice(3 * i, 3 * i + 3) for i in range(5))
LONG_STOP_S = 2.0
"""Stance runs at least this long (s) are also reported as ``zupt_long_stop`` events."""
GAP_SPEED_SIGMA = 1.5
"""Speed sigma over an IMU gap the chain is cut at, m s^-1 (about walking speed): the velocity restarts at 0
with this sigma and the position sigma grows by it times the gap."""
_EYE3 = np.eye(3)
H_ZUPT = np.hstack([np.zeros((3, 3)), np.eye(3), np.zeros((3, 9))])


def initial_covariance(cfg: EkfConfig) -> np.ndarray:
    """15x15 initial error covariance (position exact: the start defines the origin)."""
    s = np.r_[[1e-6] * 3, [cfg.init_sigma_velocity] * 3, [cfg.init_sigma_attitude] * 2, [cfg.init_sigma_yaw],
              [cfg.init_sigma_accel_bias] * 3, [cfg.init_sigma_gyro_bias] * 3]
    return np.diag(s**2)


def error_transition(R: np.ndarray, f_w: np.ndarray, dt: float) -> np.ndarray:
    """Discrete ``F`` of the error state over ``dt`` s at attitude ``R`` and world specific force ``f_w``."""
    F = np.eye(15)
    F[P, V] = _EYE3 * dt
    F[V, TH] = skew(f_w) * -dt
    F[V, BA] = F[TH, BG] = R * -dt
    return F


def process_noise(dt: float, sensor: ImuSensor, cfg: EkfConfig) -> np.ndarray:
    """Discrete ``Q`` of the error state over ``dt`` s (white accel and gyro noise; bias random walks)."""
    qa = (sensor.accel_noise_density * cfg.accel_noise_scale) ** 2  # R qa R^T = qa I
    qg = (sensor.gyro_noise_density * cfg.gyro_noise_scale) ** 2
    return np.diag(np.repeat([0.0, qa, qg, sensor.accel_random_walk**2, sensor.gyro_random_walk**2], 3) * dt)


def run_filter(imu: ImuData, sensor: ImuSensor, zv: np.ndarray, init: StaticInit, out_ns: np.ndarray,
               cfg: EkfConfig) -> dict[str, np.ndarray]:
    """Run the ES-EKF from the end of the still window. ``zv`` is the per-sample zero-velocity mask.

    Across an IMU gap longer than ``LONG_IMU_GAP_S`` the chain is cut (docs/format.md): nothing is
    integrated over the hole; the velocity restarts at 0 and the covariance grows by
    ``GAP_SPEED_SIGMA`` (position and heading are held until the next ZUPT corrects them).

    Returns arrays at the IMU sample at or before each output stamp: ``t_ns``, ``R`` (M,3,3),
    ``p`` (M,3), ``v`` (M,3), ``sigma`` (M,15), the final biases ``b_a``, ``b_g``, and ``cuts``:
    the (t_before_ns, t_after_ns) of every gap cut.
    """
    R, v, p = init.R.copy(), np.zeros(3), np.zeros(3)
    ba, bg = np.zeros(3), init.gyro_bias.copy()
    Pk = initial_covariance(cfg)
    Rz = np.eye(3) * cfg.zupt_sigma**2
    t = imu.stamps_ns
    m = len(out_ns)
    rec = {"t_ns": np.empty(m, np.int64), "R": np.empty((m, 3, 3)), "p": np.empty((m, 3)), "v": np.empty((m, 3)),
           "sigma": np.empty((m, 15))}
    j = 0
    dx0 = np.zeros(15)
    q_dt, Q = 0.0, np.zeros((15, 15))
    cuts: list[tuple[int, int]] = []
    for k in range(init.index, len(t)):
        dt = (t[k] - t[k - 1]) * 1e-9 if k > init.index else 0.0
        if dt > LONG_IMU_GAP_S:  # a hole: cut the chain, integrate nothing across it
            cuts.append((int(t[k - 1]), int(t[k])))
            v = np.zeros(3)
            Pk[V, :], Pk[:, V] = 0.0, 0.0
            Pk[V, V] = np.eye(3) * GAP_SPEED_SIGMA**2
            Pk[P, P] += np.eye(3) * (GAP_SPEED_SIGMA * dt) ** 2
        elif dt > 0.0:
            R_prev = R
            R, v, p, f_w = mechanise_step(R, v, p, imu.gyro[k - 1] - bg, imu.accel[k - 1] - ba, dt)
            if dt != q_dt:  # the IMU's period is nearly constant: Q is built once per distinct dt
                q_dt, Q = dt, process_noise(dt, sensor, cfg)
            _, Pk = predict(dx0, Pk, error_transition(R_prev, f_w, dt), Q)
            if zv[k]:
                dx, Pk = update(dx0.copy(), Pk, -v, Rz, H_ZUPT)
                p, v = p + dx[P], v + dx[V]
                R = so3_exp(dx[TH]) @ R
                ba, bg = ba + dx[BA], bg + dx[BG]
                Pk = 0.5 * (Pk + Pk.T)
        while j < m and (k + 1 == len(t) or t[k + 1] > out_ns[j]):
            rec["t_ns"][j], rec["R"][j], rec["p"][j], rec["v"][j] = t[k], R, p, v
            rec["sigma"][j] = np.sqrt(np.diag(Pk))
            j += 1
    keep = np.r_[True, np.diff(rec["t_ns"][:j]) > 0]
    out = {k_: a[:j][keep] for k_, a in rec.items()}
    out["b_a"], out["b_g"], out["cuts"] = ba, bg, cuts
    return out


def foot_sensor(seq: Sequence) -> tuple[ImuData, ImuSensor]:
    """The foot IMU stream and its description, or a ``DataError`` saying it is missing."""
    if seq.foot_imu is None:
        raise DataError(seq.root / "foot_imu" / "data.csv",
                        "zupt mode needs a foot-mounted IMU (foot_imu/ stream) and this sequence has none")
    sensor = seq.sensors.foot_imu or seq.sensors.imu
    return seq.foot_imu, sensor


def estimate_zupt(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    """ZUPT-aided INS of the foot IMU; the trajectory is the foot's track (INS heading)."""
    cfg = with_overrides(ZuptConfig(), opts.params)
    foot_sensor(seq)  # a missing foot IMU is reported before the clock offset is estimated
    clock = on_camera_clock(seq, cfg.clock)
    imu, sensor = foot_sensor(clock.seq)
    where = str(seq.root / "foot_imu" / "data.csv")
    init = static_init(imu, sensor, cfg.init, where)
    sa, sg = resolve_sigmas(cfg.detector, sensor.accel_noise_density, sensor.gyro_noise_density, sensor.rate_hz)
    _, zv = detect(imu.accel, imu.gyro, sensor.rate_hz, sa, sg, cfg.detector)
    out_ns = output_stamps(int(imu.stamps_ns[init.index]), int(imu.stamps_ns[-1]), cfg.output_rate_hz)
    res = run_filter(imu, sensor, zv, init, out_ns, cfg.ekf)
    poses = np.stack([make_T(R, p) for R, p in zip(res["R"], res["p"])])
    events = saturation_events(imu, sensor, "foot_imu")
    events += [static_init_event(init, imu), clock.event]
    starts, ends = runs(zv)
    longest = 0.0
    for s, e in zip(starts, ends):
        t0, t1 = ns_to_s(int(imu.stamps_ns[s])), ns_to_s(int(imu.stamps_ns[e - 1]))
        longest = max(longest, t1 - t0)
        events.append(event(EventType.ZUPT, t0, t1))  # camera clock: the foot IMU's less clock.foot_offset_s
        if t1 - t0 >= LONG_STOP_S:
            events.append(event(EventType.ZUPT_LONG_STOP, t0, t1))
    lost = [(ns_to_s(a), ns_to_s(b)) for a, b in res["cuts"]]
    events += [event(EventType.IMU_GAP_CUT, a, b, "foot IMU gap: velocity restarted at 0, position and heading held")
               for a, b in lost]
    info = {"estimator": "zupt_es_ekf", "detector": cfg.detector.detector, "stance_fraction": float(zv.mean()),
            "stance_phases": int(len(starts)), "longest_stance_s": longest,
            "final_yaw_sigma_rad": float(res["sigma"][-1, 8]), "accel_bias": res["b_a"].tolist(),
            "gyro_bias": res["b_g"].tolist(), "trajectory_frame": "foot IMU (not the body)", **clock.info()}
    return EstimatorOutput(Trajectory(ns_to_s(res["t_ns"]), poses, lost=lost), "ok", events, info=info, config=cfg)
