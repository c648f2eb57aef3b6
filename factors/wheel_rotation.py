"""Body rotations over short windows from wheel odometry: an IMU-free rotation source for the time-offset search.

Wheel odometry is stamped on the camera clock (``docs/format.md``), and its yaw rate does not come from the
IMU, so its windows can be compared with the gyro to find the body IMU's clock offset on a robot, where the
image estimate is not trusted (``TimeOffsetConfig.images_on_robot``). Each window's rotation is the wheel yaw
angle (trapezoidal integral of ``omega``, rad) about the base's z axis, expressed in the body frame through
the base's extrinsic rotation; its covariance is ``sigma_rad**2 I`` in the rotation block (GTSAM order
[rotation, translation]); the translation block is unused by the offset search.
"""
from __future__ import annotations

import numpy as np

from hybrid_tio.core.conventions import make_T, so3_exp
from hybrid_tio.core.relpose import RelativePose
from hybrid_tio.core.sensors import WheelSensor
from hybrid_tio.core.sequence import WheelData


def wheel_rotations(wheel: WheelData, sensor: WheelSensor, window_s: float, sigma_rad: float) -> list[RelativePose]:
    """Consecutive non-overlapping windows of at least ``window_s`` (s) between wheel samples; a window spanning
    a gap in the stream (over twice ``window_s``) is skipped. ``sigma_rad``: per-axis sigma of a window's
    rotation against the gyro's (wheel and gyro noise, gyro bias over the window), rad."""
    if window_s <= 0 or sigma_rad <= 0:
        raise ValueError(f"window_s and sigma_rad must be > 0, got {window_s} s and {sigma_rad} rad")
    t = np.asarray(wheel.stamps_ns, dtype=np.int64)
    if len(t) < 2:
        return []
    R_body_base = sensor.T_body_sensor[:3, :3]
    cov = np.diag([sigma_rad**2] * 3 + [1.0] * 3)
    # cumulative trapezoidal yaw angle at each sample, rad
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (wheel.omega[1:] + wheel.omega[:-1]) * np.diff(t) / 1e9)])
    window_ns = int(round(window_s * 1e9))
    out: list[RelativePose] = []
    i = 0
    while i < len(t) - 1:
        j = int(np.searchsorted(t, t[i] + window_ns, side="left"))
        if j >= len(t):
            break
        if t[j] - t[i] <= 2 * window_ns:
            rot = R_body_base @ np.array([0.0, 0.0, yaw[j] - yaw[i]])
            out.append(RelativePose(int(t[i]), int(t[j]), make_T(so3_exp(rot), np.zeros(3)), cov))
        i = j
    return out
