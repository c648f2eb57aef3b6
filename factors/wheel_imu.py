"""Wheel + gyro planar odometry (``run --mode wheel``), the paper's "Inertial+Wheel" pseudo ground truth.

A 4-state EKF on the wheel base frame (x forward, z up; ``sensors.wheel.T_body_sensor`` is its
pose in the body): ``x = [p_x, p_y, yaw, b]`` with ``b`` the bias of the base-vertical gyro rate.
Predict at the body-IMU rate: ``yaw += (w_z - b) dt`` (gyro rotated into the base frame) and
``p += v [cos yaw, sin yaw] dt`` (wheel speed interpolated to the IMU stamps). Each wheel sample
updates ``b`` with its yaw rate: ``z = omega_wheel``, ``h(x) = w_z - b``. The gyro sets the heading
(wheel yaw rates suffer from slip); the wheel yaw rate only makes the gyro bias observable.
The world frame is the start's base frame (yaw 0, z = 0 at the floor); the body is offset from it
by ``T_body_base``.
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import predict, update

from hybrid_tio.core.config_tree import with_overrides
from hybrid_tio.core.conventions import inv_T, make_T, ns_to_s, so3_exp
from hybrid_tio.core.errors import DataError
from hybrid_tio.core.estimator import EstimatorOutput, RunOptions
from hybrid_tio.core.events import EventType, event
from hybrid_tio.core.sensors import WheelSensor
from hybrid_tio.core.sequence import ImuData, Sequence, WheelData
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.factors.baseline_config import WheelImuConfig
from hybrid_tio.factors.clock import on_camera_clock
from hybrid_tio.factors.strapdown import output_stamps, saturation_events, static_init, static_init_event


def base_yaw_rate(imu: ImuData, T_body_base: np.ndarray) -> np.ndarray:
    """Gyro rate about the base's z axis, rad s^-1 (N,)."""
    return imu.gyro @ T_body_base[:3, :3][:, 2]


def run_filter(t_ns: np.ndarray, w_z: np.ndarray, wheel: WheelData, sensor: WheelSensor, gyro_density: float,
               gyro_rw: float, b0: float, cfg: WheelImuConfig, out_ns: np.ndarray) -> dict[str, np.ndarray]:
    """EKF over IMU stamps ``t_ns`` with base-vertical gyro ``w_z``; returns ``t_ns``, ``x`` (M,4), ``sigma`` (M,4)
    at the IMU sample at or before each output stamp."""
    x = np.array([0.0, 0.0, 0.0, b0])
    P = np.diag([1e-8, 1e-8, 1e-8, cfg.init_sigma_gyro_bias**2])
    v = np.interp(t_ns.astype(np.float64), wheel.stamps_ns.astype(np.float64), wheel.v)
    q_yaw = (gyro_density * cfg.gyro_noise_scale) ** 2
    var_v = (sensor.speed_noise * cfg.speed_noise_scale) ** 2 / sensor.rate_hz  # white speed noise -> m^2/s
    R_w = np.array([[(sensor.yaw_rate_noise * cfg.yaw_rate_noise_scale) ** 2]])
    wheel_k = np.searchsorted(wheel.stamps_ns, t_ns, side="right")  # wheel samples up to each IMU stamp
    m = len(out_ns)
    rec = {"t_ns": np.empty(m, np.int64), "x": np.empty((m, 4)), "sigma": np.empty((m, 4))}
    j = 0
    H = np.array([[0.0, 0.0, 0.0, -1.0]])
    for k in range(len(t_ns)):
        if k > 0:
            dt = (t_ns[k] - t_ns[k - 1]) * 1e-9
            c, s = np.cos(x[2]), np.sin(x[2])
            vk = v[k - 1]
            F = np.eye(4)
            F[0, 2], F[1, 2], F[2, 3] = -vk * s * dt, vk * c * dt, -dt
            u = np.array([vk * c * dt, vk * s * dt, (w_z[k - 1] - x[3]) * dt, 0.0])
            Q = np.zeros((4, 4))
            Q[:2, :2] = np.outer([c, s], [c, s]) * var_v * dt
            Q[2, 2], Q[3, 3] = q_yaw * dt, gyro_rw**2 * dt
            _, P = predict(x, P, F, Q)
            x = x + u
            for i in range(wheel_k[k - 1], wheel_k[k]):
                wz = np.interp(float(wheel.stamps_ns[i]), t_ns.astype(np.float64), w_z)
                x, P = update(x, P, np.array([wheel.omega[i] - wz]), R_w, H)  # y = omega - (w_z - b)
        while j < m and (k + 1 == len(t_ns) or t_ns[k + 1] > out_ns[j]):
            rec["t_ns"][j], rec["x"][j], rec["sigma"][j] = t_ns[k], x, np.sqrt(np.diag(P))
            j += 1
    keep = np.r_[True, np.diff(rec["t_ns"][:j]) > 0]
    return {k_: a[:j][keep] for k_, a in rec.items()}


def estimate_wheel(seq: Sequence, opts: RunOptions) -> EstimatorOutput:
    """Planar wheel + gyro odometry of the robot base, output as body poses."""
    cfg = with_overrides(WheelImuConfig(), opts.params)
    if seq.wheel is None:
        raise DataError(seq.root / "wheel" / "data.csv",
                        "wheel mode needs wheel odometry (wheel/ stream) and this sequence has none")
    clock = on_camera_clock(seq, cfg.clock)  # the wheel stream is on the camera clock already
    seq = clock.seq
    sensor = seq.sensors.wheel or WheelSensor(rate_hz=50.0)
    imu_s = seq.sensors.imu
    init = static_init(seq.imu, imu_s, cfg.init, str(seq.root / "imu" / "data.csv"))
    T_body_base = sensor.T_body_sensor
    imu = seq.imu
    i0 = init.index
    t_ns = imu.stamps_ns[i0:]
    w_z = base_yaw_rate(ImuData(t_ns, imu.gyro[i0:], imu.accel[i0:]), T_body_base)
    b0 = float(init.gyro_bias @ T_body_base[:3, :3][:, 2])
    out_ns = output_stamps(int(t_ns[0]), int(t_ns[-1]), cfg.output_rate_hz)
    res = run_filter(t_ns, w_z, seq.wheel, sensor, imu_s.gyro_noise_density, imu_s.gyro_random_walk, b0, cfg, out_ns)
    T_base_body = inv_T(T_body_base)
    poses = np.stack([make_T(so3_exp(np.array([0.0, 0.0, x[2]])), np.array([x[0], x[1], 0.0])) @ T_base_body
                      for x in res["x"]])
    events = saturation_events(imu, imu_s, "imu")
    events += [static_init_event(init, imu), clock.event]
    if seq.platform != "robot":
        events.append(event(EventType.WARNING, ns_to_s(int(t_ns[0])),
                            message=f"wheel mode on a {seq.platform!r} sequence"))
    info = {"estimator": "wheel_gyro_ekf", "final_gyro_bias_z": float(res["x"][-1, 3]),
            "final_yaw_sigma_rad": float(res["sigma"][-1, 2]), **clock.info()}
    return EstimatorOutput(Trajectory(ns_to_s(res["t_ns"]), poses), "ok", events, info=info, config=cfg)
