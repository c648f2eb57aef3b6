"""Small, well-formed sequences written with the project's own writer, for tests that need data on disk."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from hybrid_tio.core.conventions import GRAVITY_W, R_from_euler, make_T
from hybrid_tio.core.sensors import CameraSensor, ImuSensor, Radiometry, Sensors
from hybrid_tio.core.trajectory import Trajectory
from hybrid_tio.core.writer import SequenceWriter

R_BODY_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Forward-looking OpenCV camera on a body with x forward, z up: camera z -> body x, x -> -y, y -> -z."""


def write_tiny_sequence(root: Path, *, n_frames: int = 6, rate_hz: float = 10.0, width: int = 16, height: int = 12,
                        seed: int = 0) -> Path:
    """A static, well-formed sequence: thermal + IMU at rest (100 Hz) + ground truth. Returns the folder."""
    rng = np.random.default_rng(seed)
    sensors = Sensors(
        thermal=CameraSensor(rate_hz=rate_hz, width=width, height=height,
                             intrinsics=[10.0, 10.0, width / 2, height / 2], radiometry=Radiometry()),
        imu=ImuSensor(rate_hz=100.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5, accel_noise_density=1e-3,
                      accel_random_walk=1e-4),
    )
    w = SequenceWriter(root, name="tiny", platform="handheld", sensors=sensors)
    t_ns = (np.arange(n_frames) * (1e9 / rate_hz)).astype(np.int64) + 1_000_000_000
    for t in t_ns:
        w.add_frame("thermal", int(t), (16384 + rng.integers(0, 50, size=(height, width))).astype(np.uint16))
    imu_t = np.arange(int(t_ns[0]) - 100_000_000, int(t_ns[-1]) + 100_000_000, 10_000_000, dtype=np.int64)
    w.write_imu("imu", imu_t, np.zeros((len(imu_t), 3)), np.tile([0.0, 0.0, 9.80665], (len(imu_t), 1)))
    w.write_groundtruth(Trajectory(t_ns / 1e9, np.repeat(make_T(np.eye(3), np.zeros(3))[None], n_frames, axis=0)))
    return w.close(tags=["test"])


def write_moving_sequence(root: Path, *, seconds: float = 4.0, rate_hz: float = 15.0, width: int = 64,
                          height: int = 48, yaw_rate: float = 0.6, speed: float = 0.5, seed: int = 0,
                          rgb: bool = True) -> Path:
    """A body driving a circle (constant yaw rate, rad/s, and forward speed, m/s) with a panoramic texture
    seen by a forward camera: image shift follows yaw, so the images carry the rotation. IMU at 200 Hz is exact.
    Returns the folder."""
    rng = np.random.default_rng(seed)
    fx = width / 2.0
    pano_w = int(np.ceil(2 * np.pi * fx))
    base = rng.normal(size=(height, pano_w // 4 + 1))
    tex = cv2.resize(base, (pano_w, height), interpolation=cv2.INTER_CUBIC)
    sensors = Sensors(
        thermal=CameraSensor(rate_hz=rate_hz, width=width, height=height, intrinsics=[fx, fx, width / 2, height / 2],
                             T_body_sensor=make_T(R_BODY_CAM, [0.1, 0.0, 0.05]), radiometry=Radiometry()),
        imu=ImuSensor(rate_hz=200.0, gyro_noise_density=1e-4, gyro_random_walk=1e-5, accel_noise_density=1e-3,
                      accel_random_walk=1e-4),
        rgb=CameraSensor(rate_hz=rate_hz, width=width, height=height, intrinsics=[fx, fx, width / 2, height / 2],
                         T_body_sensor=make_T(R_BODY_CAM, [0.1, 0.02, 0.05])) if rgb else None,
    )
    w = SequenceWriter(root, name=root.name, platform="handheld", sensors=sensors)
    t0 = 1_000_000_000
    n = int(seconds * rate_hz)
    t_ns = t0 + (np.arange(n) * 1e9 / rate_hz).astype(np.int64)

    def pose(t: float) -> np.ndarray:
        yaw = yaw_rate * t
        p = speed / yaw_rate * np.array([np.sin(yaw), 1 - np.cos(yaw), 0.0])
        return make_T(R_from_euler(np.array([0.0, 0.0, yaw])), p)

    for t in t_ns:
        ts = (t - t0) / 1e9
        shift = int(round(fx * yaw_rate * ts)) % pano_w
        crop = np.roll(tex, -shift, axis=1)[:, :width]
        thermal = 16000 + 400 * crop + rng.normal(0, 3, crop.shape)
        w.add_frame("thermal", int(t), thermal.clip(0, 65535).astype(np.uint16))
        if rgb:
            g = (128 + 40 * crop).clip(0, 255).astype(np.uint8)
            w.add_frame("rgb", int(t), np.stack([g, 255 - g, g // 2], axis=-1))
    imu_t = np.arange(t0 - 200_000_000, int(t_ns[-1]) + 200_000_000, 5_000_000, dtype=np.int64)
    ts = (imu_t - t0) / 1e9
    gyro = np.tile([0.0, 0.0, yaw_rate], (len(ts), 1))
    acc = []
    for t in ts:
        R = pose(t)[:3, :3]
        a_w = speed * yaw_rate * np.array([-np.sin(yaw_rate * t), np.cos(yaw_rate * t), 0.0])
        acc.append(R.T @ (a_w - GRAVITY_W))
    w.write_imu("imu", imu_t, gyro, np.array(acc))
    gt_t = np.arange(t0 - 100_000_000, int(t_ns[-1]) + 100_000_000, 10_000_000) / 1e9
    w.write_groundtruth(Trajectory(gt_t, np.stack([pose(t - t0 / 1e9) for t in gt_t])))
    return w.close(tags=["test"])


def write_suite(root: Path, **kw: object) -> Path:
    """Three short moving sequences and a manifest (train: a, b; val: c; test: c). ``kw`` goes to
    ``write_moving_sequence``. Returns ``root``."""
    for i, name in enumerate(["a", "b", "c"]):
        write_moving_sequence(root / name, seed=i, yaw_rate=0.4 + 0.2 * i, **kw)
    (root / "manifest.yaml").write_text(yaml.safe_dump({"train": ["a", "b"], "val": ["c"], "test": ["c"]}))
    return root
